"""The ``flexlink`` command line: one entry, one subcommand per job.

Subcommands come from modules with ``register(subparsers)``, which adds the module's
subcommands, each with its function ``<name>_command(args) -> int`` (``args.func``) that returns
the exit code: ``modes`` (``flexlink_plant.cli_modes``), ``design`` (``cli_design``), ``run``,
``batch`` and ``analyze`` (``cli.run``), ``compare`` (``cli.compare``), ``sweep``
(``cli.sweep``), ``tune`` (``cli.tune``), ``watch`` (``cli.watch``), ``plot`` (``cli.plot``)
and ``bag`` (``flexlink_msgs_py.cli.bag``).
Exit codes: 0 success, 1 the job ran and failed (a refused switch, an unstable loop, a missed
target), 2 bad input (file, parameter or argument), 130 interrupted.
"""

import os
import signal
import sys


def _interrupted_at_start(signum, frame):
    """SIGINT or SIGTERM before ``main`` runs: exit 130 at once, no traceback.

    Nothing is written yet, so there is nothing to close. ``os._exit``, not ``SystemExit``:
    while modules are imported the handler may run inside a finalizer, where an exception is
    reported and dropped, and the run would then go on as if no signal had come.
    """
    os._exit(130)


_MAIN_PID = os.getpid()
#: This process is the ``flexlink`` command (not a program that imports the module).
_COMMAND = os.path.basename(sys.argv[0]) == 'flexlink'


if _COMMAND:
    # The console script imports this module first: from here on an early Ctrl-C or SIGTERM
    # (while the subcommands' modules are still being imported) is an interruption, not a
    # traceback. Only for the flexlink command itself, not for a program importing us.
    for _signal in (signal.SIGINT, signal.SIGTERM):
        if signal.getsignal(_signal) is not signal.SIG_IGN:  # nohup and friends: left alone
            signal.signal(_signal, _interrupted_at_start)

import argparse  # noqa: E402 (after the handlers: an early signal is an interruption)
import importlib  # noqa: E402
from typing import Optional, Sequence  # noqa: E402

from flexlink_msgs_py.errors import interrupted, note_interrupt  # noqa: E402

__all__ = ['main', 'build_parser', 'SUBCOMMAND_MODULES']

#: Modules providing subcommands, in the order ``flexlink --help`` lists them.
SUBCOMMAND_MODULES = (
    'flexlink_plant.cli_modes',
    'flexlink_impedance_controller.cli.design',
    'flexlink_impedance_controller.cli.run',
    'flexlink_impedance_controller.cli.compare',
    'flexlink_impedance_controller.cli.sweep',
    'flexlink_impedance_controller.cli.tune',
    'flexlink_impedance_controller.cli.watch',
    'flexlink_impedance_controller.cli.plot',
    'flexlink_msgs_py.cli.bag',
)


class _OneLineParser(argparse.ArgumentParser):
    """argparse with its usage errors as one line (the usage is behind ``--help``)."""

    def error(self, message):
        self.exit(2, f'{self.prog}: {message} (see {self.prog} --help)\n')


def build_parser() -> argparse.ArgumentParser:
    """The argparse parser with every available subcommand."""
    parser = _OneLineParser(
        prog='flexlink', description='Flexible-link impedance control: modes, design, runs '
        'through the ROS 2 node graph, ROS-free batch runs, analysis of bags, sweeps.')
    subparsers = parser.add_subparsers(dest='command', metavar='COMMAND')
    subparsers.required = True
    for name in SUBCOMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as error:
            if error.name != name:
                raise
            continue
        module.register(subparsers)
    return parser


def _interrupt(signum, frame):
    """SIGINT and SIGTERM: ``KeyboardInterrupt``, once, and the interruption recorded.

    A further signal while the command stops (its cleanup is bounded: workers are ended with
    SIGKILL after a grace period, the bag is closed) is ignored instead of interrupting the
    cleanup; once it is done, one ends the process at once (:func:`_stopping`). Should the
    exception be dropped (raised inside a finalizer), the record still ends the command as
    interrupted (:func:`flexlink_msgs_py.errors.note_interrupt`).
    """
    if os.getpid() != _MAIN_PID:
        os._exit(128 + signum)  # a forked worker (sweeps, tune) that its pool terminates
    if interrupted():
        return
    note_interrupt(signum)
    raise KeyboardInterrupt


def _stopping(signum, frame):
    """A further SIGINT or SIGTERM while the command stops after one: exit 130 now."""
    os._exit(130)


def _end_interrupted():
    """After an interruption: further signals end the process at once, and worker processes
    still alive (a pool interrupted while it stopped) are ended, so that nothing at exit
    waits on them."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _stopping)
    import multiprocessing
    from flexlink_impedance_controller.experiments.workers import stop_workers
    stop_workers(multiprocessing.active_children())


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point of ``flexlink``: one error path for every subcommand.

    An expected failure (:class:`flexlink_msgs_py.errors.FlexlinkError`) prints one line and
    exits with its code; an ``OSError`` (a file that cannot be written, a full disk) one line
    and 1; SIGINT and SIGTERM exit 130; a closed standard output (``| head``) ends quietly.
    Anything else is a bug: the first line says so, then the traceback.
    """
    from flexlink_msgs_py.errors import EXIT_FAILED, EXIT_INTERRUPTED, FlexlinkError, one_line

    from flexlink_msgs_py.blas import one_blas_thread
    if signal.getsignal(signal.SIGTERM) in (signal.SIG_DFL, _interrupted_at_start):
        signal.signal(signal.SIGTERM, _interrupt)
    if signal.getsignal(signal.SIGINT) is _interrupted_at_start:
        signal.signal(signal.SIGINT, _interrupt)
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        one_blas_thread()  # small matrices: extra BLAS threads only cost cores (see .blas)
        code = args.func(args)
        if interrupted():  # a signal whose KeyboardInterrupt a finalizer dropped
            raise KeyboardInterrupt
        return code
    except KeyboardInterrupt:
        _end_interrupted()
        print('flexlink: interrupted', file=sys.stderr)
        if _COMMAND and argv is None:
            # What had to be closed is closed (the unwinding ran every finally clause); the
            # interpreter's own exit after ended workers (the pools' threads and pipes) is
            # left out: it could still fail or wait.
            for stream in (sys.stdout, sys.stderr):
                try:
                    stream.flush()
                except (OSError, ValueError):
                    pass
            os._exit(EXIT_INTERRUPTED)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        _silence_stdout()
        return 0
    except FlexlinkError as error:
        print(f'flexlink: {one_line(error)}', file=sys.stderr)
        return error.exit_code
    except OSError as error:
        where = f'{error.filename}: ' if error.filename else ''
        print(f'flexlink: {where}{error.strerror or one_line(error)}', file=sys.stderr)
        return EXIT_FAILED
    except Exception:
        import traceback
        print('flexlink: internal error (a bug in flexlink, not in your input; please report '
              'it with the command line):', file=sys.stderr)
        traceback.print_exc()
        return EXIT_FAILED


def _silence_stdout():
    """After EPIPE: point stdout at /dev/null so that the interpreter's flush cannot fail."""
    import os
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass


if __name__ == '__main__':
    sys.exit(main())
