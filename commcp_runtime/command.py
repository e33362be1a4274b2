"""Subcommands of a ``commcp``-style command line, declared by the packages that own them.

Each process package declares its :class:`Command` (name, flags, entry point) and can run it
on its own (``python -m agents``); the applications' ``commcp`` command lists them all.
This module knows none of them: every command is handed to :func:`run` by its owner. Every
command takes ``--config FILE.toml`` and dotted overrides such as ``--agent.tau2=10`` (see
:mod:`commcp_runtime.config`). Entry points are ``"module:function"`` strings imported only
when the command runs, so ``--help`` stays fast and torch-free.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from commcp_runtime.config import RunConfig, load_config
from commcp_runtime.errors import CommCPError
from commcp_runtime.process import setup_logging

OVERRIDE_HELP = "any config key as --section.key=value (e.g. --agent.tau2=10, --time.message_rate=2)"

Main = Callable[[argparse.Namespace, list[str]], int]


@dataclass(frozen=True)
class Command:
    """One subcommand: ``entry`` is the ``"module:function"`` that runs it (``main(args, overrides)``)."""

    name: str
    help: str
    entry: str
    add_arguments: Callable[[argparse.ArgumentParser], None] = lambda _parser: None
    bus: bool = True  # takes --connect / --listen / --mode
    common: bool = True  # takes --config / --run / --seed / --log-level
    aliases: tuple[str, ...] = field(default=())  # deprecated names, each said so when used
    # The config sections the command reads, listed key by key in its --help (None: all;
    # () lists none: a command that takes no configuration).
    sections: tuple[str, ...] | None = None

    def load(self) -> Main:
        module, _, func = self.entry.partition(":")
        fn: Main = getattr(importlib.import_module(module), func)
        return fn


def add_common(parser: argparse.ArgumentParser, bus: bool = True) -> None:
    parser.add_argument("--config", metavar="FILE", help="TOML run configuration")
    parser.add_argument("--run", metavar="ID", help="run id (key prefix commcp/<run>/)")
    parser.add_argument("--seed", type=int, help="master seed of the run")
    parser.add_argument(
        "--plugins",
        metavar="MODULES",
        help="modules to import first, comma-separated: a package registering scene sources or model backends",
    )
    parser.add_argument("--log-level", default="INFO", help="DEBUG, INFO, WARNING (default INFO)")
    add_zenoh_config(parser)
    if bus:
        parser.add_argument(
            "--connect",
            action="append",
            metavar="ENDPOINT",
            help="Zenoh endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable)",
        )
        parser.add_argument(
            "--listen",
            action="append",
            metavar="ENDPOINT",
            help="Zenoh endpoint to listen on (default tcp/127.0.0.1:0)",
        )
        parser.add_argument("--mode", choices=("peer", "client"), help="Zenoh session mode (default peer)")


def add_zenoh_config(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--zenoh-config",
        metavar="FILE",
        help="Zenoh JSON5 configuration (TLS, authentication, ...) the bus starts from (bus.zenoh_config)",
    )


def build_parser(commands: Sequence[Command], prog: str, description: str) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=prog, description=description, epilog=OVERRIDE_HELP)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for command in commands:
        child = sub.add_parser(
            command.name,
            help=command.help,
            description=command.help,
            epilog=_epilog(command),
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        if command.common:
            add_common(child, command.bus)
        command.add_arguments(child)
    return parser


def _epilog(command: Command) -> str:
    if not command.common or command.sections == ():
        return ""
    from commcp_runtime.config.help import keys_epilog

    return keys_epilog(command.sections)


def config_from_args(args: argparse.Namespace, overrides: Sequence[str]) -> RunConfig:
    extra = list(overrides)
    for name in ("run", "seed", "plugins"):
        if getattr(args, name, None) is not None:
            extra.append(f"{name}={getattr(args, name)}")
    if getattr(args, "connect", None):
        extra.append("bus.connect=" + ",".join(args.connect))
    if getattr(args, "listen", None):
        extra.append("bus.listen=" + ",".join(args.listen))
    if getattr(args, "mode", None):
        extra.append(f"bus.mode={args.mode}")
    if getattr(args, "zenoh_config", None):
        extra.append(f"bus.zenoh_config={args.zenoh_config}")
    return load_config(args.config, extra)


def split_overrides(rest: list[str]) -> list[str]:
    """Leftover ``--a.b=v`` or ``--a.b v`` arguments as ``a.b=v`` overrides."""
    out: list[str] = []
    i = 0
    while i < len(rest):
        arg = rest[i]
        if not arg.startswith("--") or "." not in arg.split("=")[0]:
            raise CommCPError(f"unrecognised argument {arg!r} (config overrides look like --agent.tau2=10)")
        if "=" in arg:
            out.append(arg[2:])
        elif i + 1 < len(rest):
            out.append(f"{arg[2:]}={rest[i + 1]}")
            i += 1
        else:
            raise CommCPError(f"override {arg} needs a value")
        i += 1
    return out


def _resolve_alias(commands: Sequence[Command], argv: list[str], prog: str) -> list[str]:
    for command in commands:
        if argv and argv[0] in command.aliases:
            sys.stderr.write(
                f"{prog} {argv[0]} is now {prog} {command.name}; the old name is deprecated and "
                "goes away in the next release\n"
            )
            return [command.name, *argv[1:]]
    return argv


def run(
    commands: Sequence[Command], argv: Sequence[str] | None = None, prog: str = "commcp", description: str = ""
) -> int:
    """Parse ``argv``, run the chosen command; a :class:`CommCPError` is one line on stderr, exit 2."""
    args_in = _resolve_alias(commands, list(sys.argv[1:] if argv is None else argv), prog)
    parser = build_parser(commands, prog, description)
    args, rest = parser.parse_known_args(args_in)
    command = next(c for c in commands if c.name == args.command)
    setup_logging(getattr(args, "log_level", "INFO"), getattr(args, "robot", "") or args.command)
    try:
        return command.load()(args, split_overrides(rest))
    except CommCPError as exc:  # bad input: one line (a message never spans lines), exit code 2
        message = " ".join(str(exc).splitlines())
        sys.stderr.write(f"{prog} {args.command}: error: {message}\n")
        return 2
    except KeyboardInterrupt:
        return 130


__all__ = [
    "OVERRIDE_HELP",
    "Command",
    "Main",
    "add_common",
    "add_zenoh_config",
    "build_parser",
    "config_from_args",
    "run",
    "split_overrides",
]
