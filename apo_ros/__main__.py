"""``python -m apo_ros <command> [args]``: the pip-path way to run every entry point."""
import importlib
import sys

COMMANDS = {
    "design": "apo_ros.cli.design",
    "simulate": "apo_ros.cli.simulate",
    "demo": "apo_ros.cli.demo",
    "plant": "apo_ros.ros.plant_node",
    "observer": "apo_ros.ros.observer_node",
}


def main() -> int:
    if len(sys.argv) < 2 or sys.argv[1] not in COMMANDS:
        print("usage: python -m apo_ros {" + ",".join(COMMANDS) + "} [args...]", file=sys.stderr)
        return 2
    mod = importlib.import_module(COMMANDS[sys.argv[1]])
    sys.argv = [sys.argv[1]] + sys.argv[2:]
    return mod.entry() if hasattr(mod, "entry") else mod.main()


if __name__ == "__main__":
    sys.exit(main())
