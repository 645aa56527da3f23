"""``apo_ros <command> [args]`` (or ``python -m apo_ros``): every command, from one table."""
import difflib
import importlib
import sys

from .cli.commands import COMMANDS

USAGE = "usage: apo_ros <command> [args...]   (apo_ros <command> --help for its options)"


def _help() -> str:
    w = max(map(len, COMMANDS))
    lines = [USAGE, "", "commands:"] + [f"  {name:<{w}}  {summary}" for name, (_, _, summary) in COMMANDS.items()]
    lines += ["", "The same commands after colcon build: ros2 run apo_ros <command>. Docs: README.md, docs/."]
    return "\n".join(lines)


def main() -> int:
    if len(sys.argv) < 2:
        print(_help(), file=sys.stderr)
        return 2
    name = sys.argv[1]
    if name in ("-h", "--help", "help"):
        print(_help())
        return 0
    if name not in COMMANDS:
        close = difflib.get_close_matches(name, COMMANDS, n=1)
        hint = f"; did you mean '{close[0]}'?" if close else ""
        print(f"error (parameter error): command: unknown command '{name}'{hint} (apo_ros --help lists them)",
              file=sys.stderr)
        return 2
    module, function, _ = COMMANDS[name]
    sys.argv = [name] + sys.argv[2:]
    return getattr(importlib.import_module(module), function)()


if __name__ == "__main__":
    sys.exit(main())
