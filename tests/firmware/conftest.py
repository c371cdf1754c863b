import sys
from pathlib import Path

# Helpers beside the tests (paper_np, golden) are imported by name; importlib mode does not add this folder.
sys.path.insert(0, str(Path(__file__).parent))
