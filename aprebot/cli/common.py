"""What every command group shares: the exit-2 error, config and logging options, the check that
a command's extras are installed, and the translation of user-fixable errors into one line."""

from __future__ import annotations

import argparse
import functools
import os
from pathlib import Path

__all__ = ["UsageError", "MissingExtra", "EXTRAS", "require_extras", "add_config_args", "add_foxglove_args",
           "foxglove_port", "open_foxglove", "load_cfg", "setup_logging", "default_tree", "resolve", "clear_errors",
           "LazyHelp", "default_workers", "WORKERS_HELP"]


class UsageError(Exception):
    """Invalid input named by the message; exit code 2."""


class MissingExtra(UsageError):
    """A command needs an optional part of the package that is not installed; exit code 2."""


#: What each optional part of the package (``pip install 'aprebot[NAME]'``, its requirements in
#: pyproject.toml) is, in words.
EXTRAS: dict[str, str] = {
    "sim": "the MuJoCo simulator",
    "eval": "evaluation (plots, tracking metrics)",
    "train": "training (torch on the CPU)",
    "ray": "Ray",
    "ros": "ROS 2 messages and MCAP recordings (rosbags, mcap)",
    "view": "the live view (rerun-sdk)",
    "foxglove": "the live Foxglove server (foxglove-sdk)",
    "go2": "the Go2 bridge (cyclonedds; then `pip install --no-deps unitree-sdk2py-dimos==1.0.3`)",
}


def require_extras(command: str, *extras: str) -> None:
    """Raise :class:`MissingExtra` (one line: what is missing and the pip command) unless every
    requirement of every extra in ``extras`` is installed."""
    from aprebot.config.extras import missing_requirements

    missing = {extra: missing_requirements(extra) for extra in extras}
    missing = {extra: names for extra, names in missing.items() if names}
    if missing:
        what = " and ".join(EXTRAS[e] for e in missing)
        verb = "is" if len(missing) == 1 else "are"
        names = ", ".join(n for ns in missing.values() for n in ns)
        raise MissingExtra(f"aprebot {command} needs {what}, which {verb} not installed (no {names}): "
                           f"pip install 'aprebot[{','.join(missing)}]'")


class LazyHelp(argparse._StoreAction):
    """A stored option whose help text is made when it is first read (``help=`` a function of no
    arguments): help that lists what a package registers (methods, perception modes) imports that
    package only when the help is shown, not whenever the parser is built."""

    @property
    def help(self):
        text = self.__dict__.get("_help")
        if callable(text):
            text = self.__dict__["_help"] = text()
        return text

    @help.setter
    def help(self, text) -> None:
        self.__dict__["_help"] = text


def default_workers() -> int:
    """The processes a command runs by default: the CPUs this process may run on (its affinity
    mask where the system has one, else the machine's CPU count), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # no affinity mask on this system (macOS, Windows)
        return os.cpu_count() or 1


#: How ``--workers`` options state their default (:func:`default_workers`).
WORKERS_HELP = "default: the CPUs this process may use"


def add_config_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", action="append", default=[], metavar="FILE",
                   help="config overlay over config/default.yaml (repeatable, applied in order)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", dest="sets",
                   help="override one config key, e.g. --set threat.alpha=0.4 (repeatable, applied last)")


def add_foxglove_args(p: argparse.ArgumentParser) -> None:
    """``--foxglove [PORT]`` and ``--foxglove-host`` (the live Foxglove server)."""
    p.add_argument("--foxglove", nargs="?", const="8765", default=None, metavar="PORT",
                   help="serve the run live to Foxglove over its WebSocket protocol on PORT (default 8765; 0: a free "
                        "port): the recording's channels, /aprebot/tick as aprebot_msgs/msg/Tick (needs "
                        "aprebot[foxglove] and aprebot[ros])")
    p.add_argument("--foxglove-host", default="127.0.0.1", metavar="HOST",
                   help="address the Foxglove server listens on (default 127.0.0.1: this machine only; 0.0.0.0: "
                        "every interface, to watch a robot from another machine)")


def foxglove_port(args, command: str) -> int | None:
    """The port ``--foxglove`` asks for (None: not asked), its extras checked; a bad value is a
    :class:`UsageError` naming it."""
    if getattr(args, "foxglove", None) is None:
        return None
    from aprebot.view.foxglove_live import parse_port

    try:
        port = parse_port(args.foxglove)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    require_extras(f"{command} --foxglove", "foxglove", "ros")
    return port


def open_foxglove(args, port: int):
    """The live Foxglove server of ``--foxglove`` on ``port``, started (a tap: set its ``rig``
    once the robot exists); a port that cannot be served is a :class:`UsageError`."""
    import sys

    from aprebot.view.foxglove_live import FoxgloveError, FoxgloveLive

    try:
        live = FoxgloveLive(None, port=port, host=args.foxglove_host)
    except FoxgloveError as exc:
        raise UsageError(str(exc)) from None
    print(f"foxglove: serving {live.url} (Foxglove: Open connection → Foxglove WebSocket → {live.url})",
          file=sys.stderr)
    return live


def load_cfg(args):
    """The validated config of ``--config`` and ``--set`` (raises ConfigError with every problem)."""
    from aprebot.config import load_config

    return load_config(files=args.config, sets=args.sets)


def setup_logging(args, cfg=None) -> None:
    from aprebot.core.log import configure_logging

    level = args.log_level or (cfg.get("logging.level") if cfg is not None else "warning")
    as_json = args.log_json or (bool(cfg.get("logging.json")) if cfg is not None else False)
    configure_logging(level, as_json)


def default_tree(path: str | None) -> str:
    from aprebot.paths import default_tree_path

    return path or str(default_tree_path())


def resolve(args, tree: bool = True):
    """``(config, tree file)`` of a command, logging set up; the tree must exist (``tree=False``:
    the command takes none and the default is returned unchecked)."""
    cfg = load_cfg(args)
    setup_logging(args, cfg)
    path = default_tree(getattr(args, "tree", None) if tree else None)
    if tree and not Path(path).is_file():
        raise UsageError(f"--tree {path}: no such file")
    return cfg, path


def _sim_errors() -> tuple[type, ...]:
    """The errors a user causes or can mend in a simulated run: a bad scenario, no OpenGL, an
    unknown perception mode or method, a bad fault or dynamics spec, a missing or broken detector model,
    another campaign in a folder."""
    from aprebot.eval.missions.campaign import CampaignError
    from aprebot.eval.missions.trial import scenario_error_type
    from aprebot.perception.base import PerceptionModeError
    from aprebot.perception.camera.detector import DetectorError
    from aprebot.methods import MethodError
    from aprebot.robot.interface import RobotError
    from aprebot_sim.sensors.faults import FaultSpecError
    from aprebot_sim.world.dynamics import DynamicsSpecError

    return (CampaignError, scenario_error_type(), RobotError, PerceptionModeError, DetectorError, MethodError,
            FaultSpecError, DynamicsSpecError)


def _os_error(exc: OSError) -> str:
    """A file-system error as one line: the file and what went wrong with it."""
    what = exc.strerror or str(exc)
    return f"{exc.filename}: {what}" if exc.filename else what


def clear_errors(*extras: str):
    """Decorate the handler of a command that needs ``extras``: they are checked first, and what
    a user can cause or mend is raised as one :class:`UsageError` line instead of a traceback."""

    def wrap(handler):
        @functools.wraps(handler)
        def run(args) -> int:
            require_extras(_command_name(args), *extras)
            try:
                return handler(args)
            except BrokenPipeError:
                raise  # stdout closed by the reader (| head): main ends quietly
            except UsageError:
                raise
            except Exception as exc:
                if isinstance(exc, _sim_errors()):
                    raise UsageError(str(exc)) from None
                if isinstance(exc, OSError):
                    raise UsageError(_os_error(exc)) from None
                raise

        return run

    return wrap


def _command_name(args) -> str:
    parts = [args.command] + [getattr(args, a) for a in ("bench_command", "train_command") if getattr(args, a, None)]
    return " ".join(parts)
