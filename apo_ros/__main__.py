"""``python -m apo_ros <command> [args]``: the pip-path way to run every entry point."""
import importlib
import sys

COMMANDS = {  # command: (module, function)
    "design": ("apo_ros.cli.design", "entry"),
    "simulate": ("apo_ros.cli.simulate", "entry"),
    "demo": ("apo_ros.cli.demo", "entry"),
    "plant": ("apo_ros.ros.plant_node", "main"),
    "observer": ("apo_ros.ros.observer_node", "main"),
    "record": ("apo_ros.ros.recorder", "main"),
    "play": ("apo_ros.ros.player", "main"),
    "offline": ("apo_ros.cli.bags", "offline_entry"),
    "report": ("apo_ros.cli.bags", "report_entry"),
    "recover": ("apo_ros.cli.bags", "recover_entry"),
}


def main() -> int:
    if len(sys.argv) < 2 or sys.argv[1] not in COMMANDS:
        print("usage: python -m apo_ros {" + ",".join(COMMANDS) + "} [args...]", file=sys.stderr)
        return 2
    module, function = COMMANDS[sys.argv[1]]
    sys.argv = [sys.argv[1]] + sys.argv[2:]
    return getattr(importlib.import_module(module), function)()


if __name__ == "__main__":
    sys.exit(main())
