"""Make configs/data/robot_step.csv: the robot's logged step of configs/robot_from_data.yaml.

    python configs/data/make_robot_step.py [--force]

from the repository's folder. The log is the simulator's (studies/robot_from_data.py,
``make_log``): the robot with the config's true wheel radius ``data.r`` in its own loop,
every gain 0, a wheel-speed step at ``data.step_time``, and seeded sensor noise.
"""

import argparse
import importlib.util
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent.parent


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default=str(ROOT / "configs" / "robot_from_data.yaml"))
    parser.add_argument("--force", action="store_true", help="replace an existing log")
    args = parser.parse_args(argv)
    spec = importlib.util.spec_from_file_location("robot_from_data",
                                                  ROOT / "studies" / "robot_from_data.py")
    study = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(study)
    from tuner.io import write_csv

    cfg, base = study._load(args.config)
    write_csv(ROOT / cfg.data.log, study.make_log(cfg.data, base), force=args.force)
    print(f"wrote {cfg.data.log}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
