"""Moved to ``apo_ros.files`` (the floor below core, io and the rest: core/model.py reads YAML
too). This name stays for code written against it."""
from ..files import *  # noqa: F401,F403
from ..files import (ANY_YAML, GAINS_YAML, METADATA_YAML, MODEL_YAML, SCENARIO_YAML, YAML_LIMITS,  # noqa: F401
                     YamlLimitError, YamlLimits, atomic_write_bytes, atomic_write_text, check_writable, file_sha256,
                     load_yaml, load_yaml_text, write_failed)
