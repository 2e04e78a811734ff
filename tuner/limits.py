"""The largest input tuner takes: one home for every size limit.

Each limit is checked before the work it protects starts, and a larger input is
bad input (exit status 2, one line naming the file or key and the limit), never a
hang, a ``MemoryError`` or an overflow deep inside a computation.

======================  =====================================================
limit                   what it protects
======================  =====================================================
``MAX_YAML_BYTES``      YAML files (configs, ``--plant`` files, reference
                        models): parsed in memory by PyYAML, a few seconds per
                        megabyte
``MAX_TABLE_BYTES``     CSV files (logs, target responses, reference samples)
``MAX_TABLE_ROWS``      data rows of a CSV file
``MAX_LOG_VALUE``       magnitude of every number of a log or table: sums of
                        squares over ``MAX_TABLE_ROWS`` rows stay finite
``MAX_MODEL_ORDER``     states of a plant or model mapping (a VRFT reference
                        model too), checked on its lengths before any
                        conversion
``MAX_PLANT_ORDER``     plant states the simulator's kernels take (the largest
                        generated step, ``tuner/_codegen.py``)
``MAX_DELAY_STEPS``     input delay in plant steps: every delayed step is a
                        state of the exact stability analysis
``MAX_LIFTED_STATES``   states of the lifted loop of :mod:`tuner.stability`
                        (plant, past errors, running sum, filter, lag, delay
                        line): its monodromy matrix is ``n x n`` per gain point
``MAX_STEPS``           controller steps of one run (stored trajectories)
======================  =====================================================

Examples
--------
>>> from tuner import limits
>>> limits.MAX_DELAY_STEPS + limits.MAX_PLANT_ORDER + 5 <= limits.MAX_LIFTED_STATES
True
"""

from tuner._codegen import ORDERS

__all__ = ["MAX_DELAY_STEPS", "MAX_LIFTED_STATES", "MAX_LOG_VALUE", "MAX_MODEL_ORDER",
           "MAX_PLANT_ORDER", "MAX_STEPS", "MAX_TABLE_BYTES", "MAX_TABLE_ROWS",
           "MAX_YAML_BYTES"]

#: Largest YAML file (bytes).
MAX_YAML_BYTES = 1 << 20
#: Largest CSV file (bytes): a million rows t,u,y,r at full precision fit.
MAX_TABLE_BYTES = 256 << 20
#: Most data rows of a CSV file.
MAX_TABLE_ROWS = 2_000_000
#: Largest magnitude of a number in a log or table.
MAX_LOG_VALUE = 1e100
#: Most states of a plant or model mapping.
MAX_MODEL_ORDER = 64
#: Most plant states the simulator takes (delays excluded).
MAX_PLANT_ORDER = ORDERS[-1]
#: Most states of the lifted loop of the exact stability analysis.
MAX_LIFTED_STATES = 1024
#: Most plant steps of input delay: with the largest plant, two past errors, the
#: running sum, a derivative filter and a motor lag the lifted loop still fits.
MAX_DELAY_STEPS = 1000
#: Most controller steps one run may take: stored trajectories of a longer run
#: would not fit in memory (3 arrays of 8 bytes per step).
MAX_STEPS = 10_000_000

