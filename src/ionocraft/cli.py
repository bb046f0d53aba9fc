"""Command-line interface: ``ionocraft [-v | -q] <command> ...``.

Each command lives in its own module under :mod:`ionocraft.commands` and exposes ``NAME``,
``HELP`` (its line in ``ionocraft --help``) and ``register(subparsers)``, which adds a
sub-parser whose ``func(args) -> int`` runs it. Commands are discovered automatically, so
adding one means adding one file. Only the invoked command's ``register`` runs; the others
are listed by name and help, so what a heavy command imports to build its options (torch)
costs nothing to the rest.

Shared behaviour, applied here to every command:

* help shows each option's default (unless its help already names one), and module
  docstrings used as descriptions lose their reST markup (double backticks, ``:func:`` roles);
* ``-v``/``-q`` (before or after the command) set the level of the ``ionocraft`` loggers on
  stderr: default WARNING, ``-v`` INFO, ``-vv`` DEBUG, ``-q`` ERROR;
* ``--threads N`` (before or after the command) sets the threads of torch, Numba and BLAS
  (default: :mod:`ionocraft.runtime.threads`, the CPUs this process may use, waiting
  threads yield instead of spinning);
* Ctrl-C prints one line and exits with status 130 (resumable commands say how to resume);
  output piped into a reader that stops early (``| head``) ends quietly with status 141;
* when stdout is not a terminal, rich tables are laid out 200 columns wide (``COLUMNS``, if
  set, wins) so that key columns wrap instead of being cut.
"""

from __future__ import annotations

import argparse
import functools
import importlib
import logging
import os
import pkgutil
import re
import sys
import textwrap
from collections.abc import Sequence
from typing import Any

import ionocraft.commands

RESUMABLE = frozenset({"reproduce", "mbrl"})
"""Commands that continue where they stopped when given again."""
PIPE_WIDTH = 200
EXIT_INTERRUPTED = 130
EXIT_BROKEN_PIPE = 141

_ROLE = re.compile(r":(?:py:)?(?:func|mod|class|meth|attr|data|obj|exc|const|ref|doc)"
                   r":`(~?)([^`]+)`")
_LITERAL = re.compile(r"``(.+?)``", re.DOTALL)


def _role(m: re.Match[str]) -> str:
    short, target = m.group(1), m.group(2)
    if target.endswith(">") and "<" in target:  # :ref:`title <target>`
        return target[: target.index("<")].strip()
    return target.rsplit(".", 1)[-1] if short else target


def strip_rest(text: str) -> str:
    """Plain text from reST markup: ``:func:`x.y``` -> x.y (``~x.y`` -> y), double
    backticks dropped, a paragraph-ending ``::`` -> ``:``."""
    text = _ROLE.sub(_role, text)
    text = _LITERAL.sub(r"\1", text)
    return re.sub(r"(\S)::(?=[ \t]*(?:\n|$))", r"\1:", text)


class HelpFormatter(argparse.HelpFormatter):
    """Defaults in help, reST stripped, paragraphs rewrapped but literal blocks, lists and
    examples (indented lines) kept as written."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = strip_rest(action.help or "")
        default = action.default
        if ("%(default)" in text or "default" in text.lower() or default is None
                or default is False or default is argparse.SUPPRESS or default == []
                or f"({default})" in text
                or isinstance(action, argparse._VersionAction | argparse._HelpAction
                              | argparse._CountAction)):
            return text
        if action.option_strings or action.nargs in (argparse.OPTIONAL,
                                                     argparse.ZERO_OR_MORE):
            text += " (default: %(default)s)"
        return text.strip()

    def _fill_text(self, text: str, width: int, indent: str) -> str:
        text = strip_rest(textwrap.dedent(text)).strip("\n")
        out = []
        for para in re.split(r"\n\s*\n", text):
            lines = para.splitlines()
            keep = any(ln.startswith((" ", "\t")) for ln in lines) or any(
                re.match(r"\s*([-*]|\w[.)]|\d+[.)])\s", ln) for ln in lines)
            if keep:
                out.append("\n".join(indent + ln for ln in lines))
            else:
                out.append(textwrap.fill(" ".join(ln.strip() for ln in lines), width,
                                         initial_indent=indent, subsequent_indent=indent,
                                         break_on_hyphens=False))
        return "\n\n".join(out)


class Parser(argparse.ArgumentParser):
    """Every (sub)parser uses :class:`HelpFormatter`; an option given without help still
    shows its default."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs["formatter_class"] = HelpFormatter
        super().__init__(*args, **kwargs)

    def add_argument(self, *args: Any, **kwargs: Any) -> argparse.Action:
        action = super().add_argument(*args, **kwargs)
        if action.help is None and action.option_strings and action.default not in (
                None, False, argparse.SUPPRESS):
            action.help = "default: %(default)s"
        return action


def _add_verbosity(p: argparse.ArgumentParser, top: bool) -> None:
    default = 0 if top else argparse.SUPPRESS
    p.add_argument("--threads", type=int, default=None if top else argparse.SUPPRESS,
                   metavar="N",
                   help="threads for torch, Numba and BLAS (default: the CPUs this process "
                        "may use, from its affinity and cgroup quota; env IONOCRAFT_THREADS)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("-v", "--verbose", action="count", default=default,
                   help="more log output on stderr (-v INFO, -vv DEBUG)")
    g.add_argument("-q", "--quiet", action="count", default=default,
                   help="only errors in the log output on stderr")


@functools.lru_cache(maxsize=1)
def _commands() -> dict[str, Any]:
    """Each command module by the name it registers (:data:`NAME`); importing one is cheap,
    its ``register`` may import what its options need (torch for ``mbrl``)."""
    modules = {}
    for info in sorted(pkgutil.iter_modules(ionocraft.commands.__path__), key=lambda m: m.name):
        if not info.name.startswith("_"):
            module = importlib.import_module(f"ionocraft.commands.{info.name}")
            modules[module.NAME] = module
    return modules


_OPTIONS_WITH_VALUE = frozenset({"--threads"})


def command_in(argv: Sequence[str], names: Sequence[str]) -> str | None:
    """The command that ``argv`` invokes: its first word that is not a top-level option (or
    an option's value), if that word is a command name; None otherwise (``--help``, no
    command, a misspelt one)."""
    skip = False
    for word in argv:
        if skip:
            skip = False
        elif word in _OPTIONS_WITH_VALUE:
            skip = True
        elif not word.startswith("-"):
            return word if word in names else None
    return None


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The parser of every command; with ``only``, that command's in full and the others'
    name and one-line help only (``only=""``: every command that way), so that
    ``ionocraft --help`` and a light command do not import what a heavy one needs (torch).
    ``ionocraft --help`` went from 2.3-3.7 s to 0.5 s."""
    parser = Parser(
        prog="ionocraft",
        description="Simulator, nonholonomic analysis and model-based RL for the ionocraft.",
    )
    parser.add_argument("--version", action="version", version=f"ionocraft {_version()}")
    _add_verbosity(parser, top=True)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    sub.required = True
    for name, module in _commands().items():
        if only is None or name == only:
            module.register(sub)
        else:
            sub.add_parser(name, help=module.HELP)
    for p in sub.choices.values():
        try:
            _add_verbosity(p, top=False)
        except argparse.ArgumentError:  # the command has its own -v / -q
            pass
    return parser


def _version() -> str:
    from ionocraft import __version__

    return __version__


class _StderrHandler(logging.StreamHandler):  # type: ignore[type-arg]
    """Writes to whatever ``sys.stderr`` is now (test capture, redirection)."""

    _ionocraft_cli = True

    @property  # type: ignore[override]
    def stream(self) -> Any:
        return sys.stderr

    @stream.setter
    def stream(self, value: Any) -> None:
        pass


def log_level(verbose: int = 0, quiet: int = 0) -> int:
    """WARNING by default, INFO with -v, DEBUG with -vv, ERROR with -q."""
    if quiet:
        return logging.ERROR
    return max(logging.DEBUG, logging.WARNING - 10 * verbose)


def _setup_logging(level: int) -> logging.Handler:
    logger = logging.getLogger("ionocraft")
    for h in list(logger.handlers):
        if getattr(h, "_ionocraft_cli", False):
            logger.removeHandler(h)
    handler = _StderrHandler()
    handler.setLevel(level)
    handler.setFormatter(logging.Formatter("%(levelname)s %(name)s: %(message)s"))
    logger.addHandler(handler)
    if logger.level == logging.NOTSET or logger.level > level:
        logger.setLevel(level)
    return handler


def _silence_stdout() -> None:
    """After a broken pipe: point stdout at /dev/null so the interpreter's final flush
    does not raise again."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass


def main(argv: Sequence[str] | None = None) -> int:
    from ionocraft.runtime.executor import WorkerLost

    try:
        words = sys.argv[1:] if argv is None else list(argv)
        only = command_in(words, list(_commands())) or ""  # no command: help or an error
        args = build_parser(only=only).parse_args(words)
    except KeyboardInterrupt:
        print("ionocraft: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    handler = _setup_logging(log_level(args.verbose, args.quiet))
    if args.threads is not None:
        from ionocraft.runtime.threads import apply

        try:
            apply(args.threads)
        except ValueError as exc:
            print(f"ionocraft: error: --threads: {exc}", file=sys.stderr)
            return 2
    set_columns = not _isatty(sys.stdout) and "COLUMNS" not in os.environ
    if set_columns:
        os.environ["COLUMNS"] = str(PIPE_WIDTH)
    try:
        code = int(args.func(args) or 0)
        sys.stdout.flush()
        return code
    except (ValueError, FileNotFoundError) as exc:
        print(f"ionocraft {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except WorkerLost as exc:
        print(f"ionocraft {args.command}: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        hint = "; run the same command again to resume" if args.command in RESUMABLE else ""
        print(f"ionocraft {args.command}: interrupted{hint}", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        _silence_stdout()
        return EXIT_BROKEN_PIPE
    finally:
        logging.getLogger("ionocraft").removeHandler(handler)
        if set_columns:
            os.environ.pop("COLUMNS", None)


def _isatty(stream: Any) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
