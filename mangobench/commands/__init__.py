"""Subcommands of the `mango` CLI (see mangobench/cli.py for the contract), and what they share with the
scripts and benchmarks, which are commands too: the one-line argument parser, argument types (numbers are
range-checked when the command line is parsed, so a bad value is a one-line error naming its flag before any
work starts), and ``run_script``, the CLI's error contract for a script's ``main``."""

import argparse
import sys


class OneLineErrorParser(argparse.ArgumentParser):
    def error(self, message):  # one line, not argparse's usage dump
        self.exit(2, f"{self.prog}: error: {message} (see `{self.prog} --help`)\n")


def run_script(main, prog: str, argv=None) -> int:
    """``main(argv)`` of a script or benchmark under the CLI's contract: bad input (``ValueError``,
    ``FileNotFoundError``) is one line, ``PROG: error: ...``, and exit code 2; Ctrl-C is exit code 130."""
    try:
        return int(main(argv) or 0)
    except (ValueError, FileNotFoundError) as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130


def _number(kind, low, inclusive=True):
    def parse(text):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {'an integer' if kind is int else 'a number'}, got {text!r}") from None
        if value != value or (value < low if inclusive else value <= low):  # NaN, or out of range
            raise argparse.ArgumentTypeError(f"must be {'>=' if inclusive else '>'} {low}, got {text}")
        return value

    parse.__name__ = f"{kind.__name__} {'>=' if inclusive else '>'} {low}"
    return parse


positive_int = _number(int, 1)  # counts that must be at least one: steps, batch, episodes, widths, intervals
nonnegative_int = _number(int, 0)  # counts where 0 means "none" or "off", seeds, thread counts (0: default)
nonnegative_float = _number(float, 0.0)  # noise scales


def duration(seconds: float) -> str:
    """Seconds as a person reads them: '0.4 s', '12 s', '3 min 05 s', '2 h 07 min'."""
    if seconds < 10:
        return f"{seconds:.1f} s"
    s = int(round(seconds))
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s // 3600} h {s % 3600 // 60:02d} min"
