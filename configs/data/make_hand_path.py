"""Make configs/data/hand_path.csv: a recorded hand path of configs/robot_plane.yaml.

    python configs/data/make_hand_path.py [--force]

from the repository's folder. A hand that wanders ahead of the robot: it moves away at
0.15 m/s on average, swaying left and right (two sines of periods 7 s and 3.1 s), sampled
at 50 Hz for 20 s with 2 mm of seeded measurement noise (a hand tracked by a camera).
"""

import argparse
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent.parent


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--force", action="store_true", help="replace an existing file")
    args = parser.parse_args(argv)
    from tuner.io import write_text

    rng = np.random.default_rng(7)
    t = np.arange(1001) * 0.02
    x = 1.0 + 0.15 * t + 0.1 * np.sin(2 * np.pi * t / 3.1) + rng.normal(0, 0.002, t.size)
    y = 0.4 * np.sin(2 * np.pi * t / 7.0) + rng.normal(0, 0.002, t.size)
    lines = ["t,x,y"] + [f"{a:.2f},{b:.6f},{c:.6f}" for a, b, c in zip(t, x, y)]
    write_text(ROOT / "configs" / "data" / "hand_path.csv", "\n".join(lines) + "\n",
               force=args.force)


if __name__ == "__main__":
    main()
