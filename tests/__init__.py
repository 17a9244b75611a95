from pathlib import Path

#: The repository root (tests in any folder read docs and data through it).
REPO_ROOT = Path(__file__).resolve().parents[1]
