"""The project's own errors: every bad input ends in one of these, naming what was bad."""


class ApoError(Exception):
    """Base class. ``where`` names the file, field, parameter or topic at fault."""

    def __init__(self, message: str, where: str = ""):
        self.message = message
        self.where = where
        super().__init__(f"{where}: {message}" if where else message)

    def __reduce__(self):  # pickles as itself (an error raised in a reading process, io/readproc.py)
        return type(self), (self.message, self.where)


class ModelError(ApoError):
    """A plant model file is malformed (shape, value, missing field) or unusable (pencil)."""


class AssumptionError(ApoError):
    """The model violates one of the paper's assumptions A1-A5 or a derived design condition."""


class DesignError(ApoError):
    """The LMI design failed (solver failure, infeasible) or its result did not verify."""


class GainsError(ApoError):
    """A gains parameter file is malformed; ``where`` is the parameter name."""


class ScenarioError(ApoError):
    """A scenario file is malformed."""


class BagError(ApoError):
    """A bag folder or MCAP file is missing, truncated or corrupted."""


class ParameterError(ApoError):
    """A node parameter or a command-line argument is wrong; ``where`` names it."""


# exit codes of every command and node (docs/nodes.md, README)
EXIT_OK = 0
EXIT_BAD_INPUT = 2  # a file, field, parameter or argument is wrong (also an unusable pencil)
EXIT_ASSUMPTION = 3  # the model violates an assumption of the paper
EXIT_DESIGN = 4  # infeasible LMI, solver failure, or the result did not verify
EXIT_INTERRUPTED = 130  # Ctrl-C (SIGINT), as a shell reports it
EXIT_BROKEN_PIPE = 141  # stdout closed by its reader (piped into head), as a shell reports SIGPIPE


def exit_code(exc: ApoError) -> int:
    """The documented exit code of a project error."""
    if isinstance(exc, AssumptionError):
        return EXIT_ASSUMPTION
    if isinstance(exc, DesignError):
        return EXIT_DESIGN
    return EXIT_BAD_INPUT


def error_line(exc: ApoError) -> str:
    """The one line every command and node prints for a project error: 'error (<kind>): <where>: <what>'."""
    return f"error ({type(exc).__name__.replace('Error', ' error').lower()}): {exc}"


def quote(value, limit: int = 60) -> str:
    """A short repr of ``value`` for an error message: at most ``limit`` characters, built
    without walking more than a few elements (a value from a hostile file may be huge, or
    share one list a million times)."""
    import reprlib

    r = reprlib.Repr()
    r.maxlevel, r.maxlist, r.maxtuple, r.maxdict, r.maxset = 2, 4, 4, 3, 3
    r.maxstring = r.maxother = r.maxlong = limit
    text = r.repr(value)
    return text if len(text) <= limit else text[:limit - 3] + "..."
