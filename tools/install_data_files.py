#!/usr/bin/env python3
"""Install setup.py's ``data_files`` into a prefix as symlinks to the repo.

Why: PEP 660 editable installs (``pip install -e .``) with setuptools do not
install ``data_files`` at all, so ``<venv>/share/parerr_ros/...`` (package.xml,
config/*.yaml, config/robots/*.yaml) and the ament index marker would be
missing from the venv.  colcon installs them normally; this script gives the
venv the same layout.  Symlinks keep the editable spirit: edits to an existing
YAML are seen at once (new or removed files need ``make setup`` again).

The list of files is read from setup.py itself (run with stop_after="init", so
no setuptools command runs), so it is never duplicated.

Idempotent: the package's previous share/<name> tree and index marker are
removed first, so files deleted from the repo do not linger.

Usage (from the repo root): ``.venv-jazzy/bin/python tools/install_data_files.py [PREFIX]``
"""

from __future__ import annotations

import os
import shutil
import sys
import warnings
from pathlib import Path


def main(argv: list[str]) -> int:
    repo = Path(__file__).resolve().parent.parent
    prefix = Path(argv[1] if len(argv) > 1 else sys.prefix).resolve()

    # Order matters: importing setuptools first makes `distutils` setuptools' own
    # copy, whose run_setup() cooperates with setuptools.setup() in setup.py.
    import setuptools  # noqa: F401, I001
    from distutils.core import run_setup

    os.chdir(repo)  # setup.py globs relative to the repo root
    with warnings.catch_warnings():
        # setup.py keeps tests_require for older setuptools (ROS distros); new ones warn.
        warnings.filterwarnings("ignore", message="Unknown distribution option: 'tests_require'")
        dist = run_setup(str(repo / "setup.py"), stop_after="init")
    name = dist.get_name()

    shutil.rmtree(prefix / "share" / name, ignore_errors=True)
    marker = prefix / "share/ament_index/resource_index/packages" / name
    if marker.is_symlink() or marker.exists():
        marker.unlink()

    count = 0
    for entry in dist.data_files or []:
        target_dir, files = entry if isinstance(entry, tuple) else ("", [entry])
        dest_dir = prefix / target_dir
        dest_dir.mkdir(parents=True, exist_ok=True)
        for f in files:
            src = (repo / f).resolve()
            if not src.is_file():
                print(f"install_data_files: missing {src}", file=sys.stderr)
                return 1
            dest = dest_dir / src.name
            if dest.is_symlink() or dest.exists():
                dest.unlink()
            dest.symlink_to(src)
            count += 1
    print(f"install_data_files: linked {count} file(s) of {name} into {prefix}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
