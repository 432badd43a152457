"""The expected failures of flexlink, each with its exit code (no rclpy).

Every error a user can cause (a bad file, value, argument, output folder or bag) is a
:class:`FlexlinkError`; the command line prints it as one line, ``flexlink: <message>``, and
exits with its :attr:`~FlexlinkError.exit_code`. Anything else that escapes is a bug: the
command line says so in its first line and prints the traceback.

Exit codes (documented in the README): 0 done, 1 the run failed (a refused switch, a stopped
plant, a failed write), 2 bad input, 130 interrupted (SIGINT or SIGTERM).
"""

__all__ = ['FlexlinkError', 'InputError', 'OutputError', 'one_line', 'note_interrupt',
           'interrupted', 'EXIT_OK', 'EXIT_FAILED', 'EXIT_BAD_INPUT', 'EXIT_INTERRUPTED']

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_BAD_INPUT = 2
EXIT_INTERRUPTED = 130


class FlexlinkError(Exception):
    """An expected failure; ``exit_code`` says which."""

    exit_code = EXIT_BAD_INPUT


class InputError(FlexlinkError, ValueError):
    """Bad input: a file, a value, an argument (exit 2)."""


class OutputError(InputError):
    """An output folder or file that cannot be written as asked (exit 2, nothing lost)."""


def one_line(error: object, limit: int = 600) -> str:
    """The message of ``error`` as one line (whitespace collapsed, long numbers shortened)."""
    import re
    text = ' '.join(str(error).split()) or type(error).__name__

    def shorten(match: 're.Match[str]') -> str:
        try:
            return f'{float(match.group(0)):.6g}'
        except ValueError:
            return match.group(0)
    text = re.sub(r'-?\d+\.\d{12,}(?:[eE][-+]?\d+)?', shorten, text)
    return text if len(text) <= limit else text[:limit - 3] + '...'


#: The signals (SIGINT, SIGTERM) that interrupted this process, in order.
_INTERRUPTS: list[int] = []


def note_interrupt(signum: int) -> None:
    """Record that ``signum`` interrupted the process.

    A signal handler that raises ``KeyboardInterrupt`` can run inside a finalizer (a
    ``__del__`` or a weak-reference callback at any allocation), where Python reports the
    exception and drops it. The record survives: the command's safe points
    (:func:`interrupted`) and its exit code see the interruption all the same.
    """
    _INTERRUPTS.append(signum)


def interrupted() -> bool:
    """Whether a SIGINT or SIGTERM has interrupted this process (:func:`note_interrupt`)."""
    return bool(_INTERRUPTS)
