import sys
from pathlib import Path

# the slow reference forms live beside the tests
sys.path.insert(0, str(Path(__file__).parent))
