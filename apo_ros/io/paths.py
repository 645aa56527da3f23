"""Where the package's data files (config/, launch/, bags/) are: the ament share directory of a
colcon install, <prefix>/share/apo_ros of `pip install .`, or the source tree (a checkout, or
`pip install -e .`)."""
from __future__ import annotations

import sys
from pathlib import Path

SOURCE_ROOT = Path(__file__).resolve().parents[2]  # the folder that holds apo_ros/


def share_dirs() -> list[Path]:
    """The candidate share directories, most specific first."""
    out = []
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

        try:
            out.append(Path(get_package_share_directory("apo_ros")))
        except (PackageNotFoundError, OSError, ValueError):  # OSError: AMENT_PREFIX_PATH unset
            pass
    except ImportError:  # no ROS at all: a plain pip install
        pass
    out.append(Path(sys.prefix) / "share" / "apo_ros")
    out.append(SOURCE_ROOT)
    return out


def config_file(name: str) -> Path:
    """config/<name> from the first share directory that has it (else the source tree's path,
    so that a missing file is reported with a path a user recognises)."""
    for base in share_dirs():
        p = base / "config" / name
        if p.exists():
            return p
    return SOURCE_ROOT / "config" / name
