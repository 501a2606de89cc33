"""What every command shares: the conveyor source, argument types, one-line errors, figures."""

from __future__ import annotations

import argparse
import copy
import sys

from ..config import PRESETS, ConveyorConfig, load_config, load_preset
from ..errors import ChaintensionError
from ..io.output import write_figure

__all__ = ["Parser", "add_source", "conveyor_config", "int_list", "non_negative_float",
           "nonnegative_int", "positive_float", "positive_int", "save_figure",
           "say_conveyor_warnings", "window"]


def add_source(p: argparse.ArgumentParser) -> None:
    p.add_argument("config", nargs="?", help="conveyor TOML file")
    p.add_argument("--preset", choices=PRESETS, help="an embedded preset instead of a file")


def conveyor_config(args: argparse.Namespace) -> ConveyorConfig:
    if args.config and args.preset:
        raise ChaintensionError("give either a CONFIG file or --preset, not both")
    if args.preset:
        return load_preset(args.preset)
    if args.config:
        return load_config(args.config)
    raise ChaintensionError(f"no conveyor given: pass a CONFIG file or --preset "
                            f"({', '.join(PRESETS)})")


def say_conveyor_warnings(cfg: ConveyorConfig, model) -> None:
    """Print the conveyor's warnings (:func:`chaintension.model.conveyor_warnings`) on
    stderr, one ``warning: ...`` line each, with the keys the file allows to be implausible."""
    from ..model.checks import conveyor_warnings

    if cfg.allow_implausible:
        print(f"warning: implausible values allowed for {', '.join(cfg.allow_implausible)}",
              file=sys.stderr)
    for line in conveyor_warnings(model):
        print(f"warning: {line}", file=sys.stderr)


def _number(kind: type, what: str, ok, bound: str):
    """An argparse type: ``kind(text)`` that must satisfy ``ok`` (``bound`` says how)."""

    def parse(text: str):
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        if not ok(v):
            shown = v if kind is int else f"{v:g}"
            raise argparse.ArgumentTypeError(f"expected {bound}, got {shown}")
        return v

    return parse


positive_int = _number(int, "an integer", lambda v: v >= 1, "an integer >= 1")
nonnegative_int = _number(int, "an integer", lambda v: v >= 0, "an integer >= 0")
positive_float = _number(float, "a number", lambda v: v > 0, "a number > 0")
non_negative_float = _number(float, "a number", lambda v: 0 <= v < float("inf"),
                             "a finite number >= 0")


def int_list(text: str) -> list[int]:
    try:
        return [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated integers, got {text!r}") from None


def window(text: str) -> list[float]:
    try:
        a, b = (float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected START,END in seconds, got {text!r}") from None
    if not b > a:
        raise argparse.ArgumentTypeError(f"expected END > START, got {text!r}")
    return [a, b]


def save_figure(kind: str, out: str, *args, **kwargs) -> None:
    """Draw with :mod:`chaintension.plot` (``simulation``, ``estimate`` or ``loop``) and save
    (atomically: :func:`chaintension.io.output.write_figure`)."""
    import matplotlib

    matplotlib.use("Agg")
    from .. import plot

    drawn = getattr(plot, "plot_loop" if kind == "loop" else f"{kind}_figure")(*args, **kwargs)
    fig = getattr(drawn, "figure", drawn)  # plot_loop returns its axes
    write_figure(fig, out, dpi=120)
    print(f"wrote {out}")


class DefaultsFormatter(argparse.HelpFormatter):
    """Help that shows every option's default, ``(default: X)``, also where the option has
    no help text (argparse's ``ArgumentDefaultsHelpFormatter`` skips those); flags and
    options whose default is ``None`` (chosen at run time, said in their help) show none."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        if (default is None or default is argparse.SUPPRESS or isinstance(default, bool)
                or "%(default)" in text or "(default: " in text or not action.option_strings):
            return text
        shown = ",".join(str(x) for x in default) if isinstance(default, list) else "%(default)s"
        return f"{text} (default: {shown})".lstrip()

    def _format_action(self, action: argparse.Action) -> str:
        if action.help is None and self._get_help_string(action):
            action = copy.copy(action)  # argparse prints no help line for help=None
            action.help = self._get_help_string(action)
        return super()._format_action(action)


class Parser(argparse.ArgumentParser):
    """argparse with one-line errors (``chaintension: error: ...``), exit code 2, and every
    default in ``--help`` (:class:`DefaultsFormatter`)."""

    def __init__(self, *args, **kwargs) -> None:
        kwargs.setdefault("formatter_class", DefaultsFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str):  # noqa: D401 - argparse API
        self.exit(2, f"chaintension: error: {message} (see `{self.prog} --help`)\n")
