"""The Fast DDS profile a node of ours runs with (config/fastdds_observer.xml), set before ROS starts.

Fast DDS reads its XML profiles from the file FASTRTPS_DEFAULT_PROFILES_FILE names when the
process creates its first participant; a node of ours points it at its own file unless the user
has set it (or FASTDDS_DEFAULT_PROFILES_FILE) - a user's profile file always wins. Other
middlewares ignore the variables. What the file sets and why: docs/nodes.md (failure behaviour).
"""
from __future__ import annotations

import os

from ..io.paths import config_file

__all__ = ["use_profile"]


def use_profile(name: str, qos_from_xml: bool = False) -> bool:
    """Point Fast DDS at ``config/<name>`` unless a profile file is already set; with
    ``qos_from_xml`` also keep rmw_fastrtps from overriding the file's memory policy
    (RMW_FASTRTPS_USE_QOS_FROM_XML=1; depth, reliability and durability still come from the
    node's QoS profiles). Returns whether the package's file is used."""
    xml = config_file(name)
    if not xml.exists() or os.environ.get("FASTRTPS_DEFAULT_PROFILES_FILE") or \
            os.environ.get("FASTDDS_DEFAULT_PROFILES_FILE"):
        return False
    os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(xml)
    if qos_from_xml:
        os.environ.setdefault("RMW_FASTRTPS_USE_QOS_FROM_XML", "1")
    return True
