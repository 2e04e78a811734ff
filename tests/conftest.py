import os
import sys
from pathlib import Path

from hypothesis import settings

# the slow reference forms live beside the tests
sys.path.insert(0, str(Path(__file__).parent))

# No test may depend on wall-clock time: the first call of a numba function
# compiles it (seconds on a cold cache), which hypothesis' default 200 ms
# deadline reports as a flaky failure. CI also derandomises, so a run is
# reproducible from the commit alone; locally new examples keep being explored.
settings.register_profile("dev", deadline=None)
settings.register_profile("ci", deadline=None, derandomize=True, print_blob=True)
settings.load_profile(os.environ.get("TUNER_HYPOTHESIS_PROFILE", "dev"))
