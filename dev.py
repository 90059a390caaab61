#!/usr/bin/env python3
"""Set up and run the project with nothing but python3 (3.11+).

    python3 dev.py vessel [usv up flags]   create .venv if needed, then run a simulated vessel
    python3 dev.py test [pytest flags]     create .venv if needed, then run the tests
    python3 dev.py usv ARGS                any usv command inside the environment
"""

from __future__ import annotations

import os
import subprocess
import sys
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parent
VENV = Path(os.environ.get("USV_VENV", ROOT / ".venv"))
PY = VENV / "bin" / "python"
STAMP = VENV / ".installed"


def ensure_env() -> None:
    if not PY.exists():
        print(f"creating {VENV}", flush=True)
        venv.EnvBuilder(with_pip=True).create(VENV)
    deps = (ROOT / "pyproject.toml").stat().st_mtime
    if not STAMP.exists() or STAMP.stat().st_mtime < deps:
        print("installing the project and its dependencies", flush=True)
        subprocess.check_call([PY, "-m", "pip", "install", "-q", "--upgrade", "pip"])
        subprocess.check_call([PY, "-m", "pip", "install", "-q", "-e", f"{ROOT}[dev]"])
        STAMP.touch()


def main(argv: list[str]) -> int:
    if not argv or argv[0] not in ("vessel", "test", "usv"):
        print(__doc__)
        return 2
    ensure_env()
    cmd, rest = argv[0], argv[1:]
    if cmd == "test":
        args = [PY, "-m", "pytest", *rest]
        os.chdir(ROOT)  # pytest finds its configuration and tests from the repository
    elif cmd == "vessel":
        args = [PY, "-m", "usv", "up", *rest]
    else:
        args = [PY, "-m", "usv", *rest]
    # usv runs in the caller's directory (relative paths are the user's); it imports from here
    os.environ["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT),
                                                             os.environ.get("PYTHONPATH")]))
    os.execv(str(PY), [str(a) for a in args])


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
