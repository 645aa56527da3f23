"""Where the package's data files are: the ament share directory when installed (colcon or
`pip install .`), else the source tree."""
from __future__ import annotations

from pathlib import Path

SOURCE_ROOT = Path(__file__).resolve().parents[2]  # the folder that holds apo_ros/


def share_dir() -> Path:
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

        try:
            return Path(get_package_share_directory("apo_ros"))
        except (PackageNotFoundError, OSError):  # OSError: AMENT_PREFIX_PATH unset
            pass
    except ImportError:
        pass
    return SOURCE_ROOT


def config_file(name: str) -> Path:
    for base in (share_dir(), SOURCE_ROOT):
        p = base / "config" / name
        if p.exists():
            return p
    return SOURCE_ROOT / "config" / name
