"""The house rules, checked: import layers (import-linter), the wheel's package list, module size."""
from __future__ import annotations

import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TOPS = {"protocol": "musclenet.protocol", "plant": "musclenet.plant", "nodes": "musclenet.nodes"}


def test_import_contracts_hold() -> None:
    exe = shutil.which("lint-imports", path=str(Path(sys.executable).parent))
    assert exe is not None, "import-linter is not installed (uv sync)"
    proc = subprocess.run([exe], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "0 broken" in proc.stdout


def test_every_subpackage_is_in_the_wheel_list() -> None:
    """setuptools' explicit ``packages`` list silently drops a folder it does not name."""
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    on_disk = set()
    for top, name in TOPS.items():
        for init in (ROOT / top).rglob("__init__.py"):
            rel = init.parent.relative_to(ROOT / top).parts
            on_disk.add(".".join([name, *rel]))
    missing = on_disk - listed
    assert missing == set(), f"folders with __init__.py missing from pyproject packages: {missing}"
    # "musclenet" itself is entry/ (only __main__.py, for `python -m musclenet`): a namespace
    assert (ROOT / "entry" / "__main__.py").is_file() and not (ROOT / "entry" / "__init__.py").exists()
    assert listed - on_disk == {"musclenet"}, f"packages listed without a folder: {listed - on_disk}"


def test_no_folder_of_modules_lacks_an_init() -> None:
    """A folder of modules without ``__init__.py`` would be a namespace package: not in the wheel."""
    missing = sorted(str(d.relative_to(ROOT)) for top in TOPS for d in (ROOT / top).rglob("*")
                     if d.is_dir() and d.name != "__pycache__" and any(d.glob("*.py"))
                     and not (d / "__init__.py").exists())
    assert missing == []


#: the house rule: a module over this many lines is split along its seams
MAX_MODULE_LINES = 450


def test_no_product_module_is_over_the_line_limit() -> None:
    big = {str(p.relative_to(ROOT)): n for top in TOPS for p in (ROOT / top).rglob("*.py")
           if (n := len(p.read_text().splitlines())) > MAX_MODULE_LINES}
    assert big == {}, f"split these along their seams: {big}"
