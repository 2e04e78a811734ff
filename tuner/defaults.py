"""One home for the toolkit's defaults: the gain names, the paper's gains, the bounds.

Paper mode itself is the defaults of :class:`tuner.settings.SimulationSettings`
(SPEC section 1). Everything else that would otherwise be written twice lives
here, and every module that needs it imports it.

Examples
--------
>>> from tuner.defaults import GAINS, PAPER_GAINS, DEFAULT_BOUNDS
>>> GAINS
('kp', 'ki', 'kd')
>>> dict(PAPER_GAINS), DEFAULT_BOUNDS["kd"]
({'kp': 10.8, 'ki': 17.7, 'kd': 3.2}, (0.0, 6.0))
"""

from types import MappingProxyType

__all__ = ["BOUND_FACTORS", "DEFAULT_BOUNDS", "DEFAULT_WEIGHTS", "GAINS", "MIN_STEADY_CYCLES",
           "PAPER_GAINS", "NEUTRAL_STRUCTURE", "PAPER_UNSTABLE_GAINS", "PARAMETERS",
           "PARAMETER_BOUNDS", "SAFE_GAIN_MARGIN", "STRUCTURE_PARAMETERS", "TRACK_HALF_WIDTH",
           "WHEEL_RADIUS"]

#: The gain names, in the order of every gain vector and gain axis.
GAINS = ("kp", "ki", "kd")

#: Derived bounds from a plant's ultimate gain Ku and period Tu: ``kp <= 1.0 Ku``,
#: ``ki <= 2.0 Ku/Tu``, ``kd <= 0.3 Ku Tu`` (tuner.design for one loop,
#: tuner.network_design for each loop of a network).
BOUND_FACTORS = MappingProxyType({"kp": 1.0, "ki": 2.0, "kd": 0.3})

#: The controller's parameters beyond the three gains (2-DOF PID, feedforward, a tuned
#: derivative filter), by the name gains dicts, bounds and results give them -> the
#: setting that holds a fixed value: set-point weights b (proportional) and c
#: (derivative), reference feedforward kff, measured-disturbance feedforward kdff, the
#: derivative filter's time constant tf.
STRUCTURE_PARAMETERS = MappingProxyType({
    "b": "setpoint_weight", "c": "derivative_weight", "kff": "feedforward",
    "kdff": "disturbance_feedforward", "tf": "derivative_filter"})

#: The structure parameters' neutral values: the paper's one-degree-of-freedom PID.
NEUTRAL_STRUCTURE = MappingProxyType({"b": 1.0, "c": 1.0, "kff": 0.0, "kdff": 0.0, "tf": 0.0})

#: Every controller parameter, in the order of every parameter vector.
PARAMETERS = GAINS + tuple(STRUCTURE_PARAMETERS)

#: Default bounds of the structure parameters that have a natural range (the set-point
#: weights; the disturbance feedforward around its ideal -1 at the plant input). kff
#: and tf scale with the plant: their bounds are derived from it (``tuner.design``)
#: or given.
PARAMETER_BOUNDS = MappingProxyType({"b": (0.0, 1.0), "c": (0.0, 1.0), "kdff": (-2.0, 1.0)})

#: The paper's hand-tuned gains.
PAPER_GAINS = MappingProxyType({"kp": 10.8, "ki": 17.7, "kd": 3.2})

#: The paper's unstable example: the hand-tuned gains with Kd = 5.1.
PAPER_UNSTABLE_GAINS = MappingProxyType({**PAPER_GAINS, "kd": 5.1})

#: Default box bounds of the gains (objectives, configs, boundary searches).
DEFAULT_BOUNDS = MappingProxyType({"kp": (0.0, 30.0), "ki": (0.0, 40.0), "kd": (0.0, 6.0)})

#: Default metric weights: the paper's criteria (overshoot in %, settling in s,
#: 100 per metre of steady-state error).
DEFAULT_WEIGHTS = MappingProxyType({"overshoot": 1.0, "settling_time": 1.0,
                                    "steady_state_error": 100.0})

#: Fewest steady limit cycles a relay analysis estimates from; a relay plan must run at
#: least as many (:mod:`tuner.relay_experiment`, :mod:`tuner.relay`).
MIN_STEADY_CYCLES = 3

#: Wheel radius (m) of the paper's robot (its plant ``r/s``).
WHEEL_RADIUS = 0.05

#: The track-width parameter ``b`` of the paper's kinematic matrix (half the distance
#: between the wheels, m). The paper gives no value; 0.1 m suits its 5 cm wheels.
TRACK_HALF_WIDTH = 0.1

#: Smallest exact gain margin a suggestion handed to hardware must have on the model
#: (the default of ``safety.gain_margin_min`` of ``tuner ask``; the relay's hand-off).
SAFE_GAIN_MARGIN = 2.0
