"""One progress bar for every long step: a live tqdm bar on a terminal, one summary line in a log.

On a terminal (stderr is a TTY) :func:`progress_bar` is a tqdm bar that erases itself when done.
Redirected to a file or pipe, a live bar would leave carriage returns and, when bars nest, cursor
escape codes in the log; there it prints nothing while it runs and one plain line when it closes
normally (``desc: 12/12 iter in 3.4 s (objective=-1.2e+04)``), and nothing if an error or Ctrl-C
is on its way out.
"""

from __future__ import annotations

import sys
import time

__all__ = ["progress_bar"]


def progress_bar(iterable=None, *, desc: str, total: int | None = None, unit: str = "it", initial: int = 0,
                 disable: bool = False, **tqdm_options):
    """A tqdm-like bar on stderr (see the module docstring); ``disable`` shows nothing at all."""
    if iterable is not None and total is None:
        try:
            total = len(iterable)
        except TypeError:
            total = None
    if disable:
        return _LogLine(iterable, desc, total, unit, initial, quiet=True)
    if sys.stderr.isatty():
        from tqdm import tqdm

        return tqdm(iterable, desc=desc, total=total, unit=unit, initial=initial, file=sys.stderr, leave=False,
                    **tqdm_options)
    return _LogLine(iterable, desc, total, unit, initial, quiet=False)


class _LogLine:
    """The redirected-output bar: counts like tqdm (``n``, ``update``, ``set_postfix``), writes one line at close."""

    def __init__(self, iterable, desc, total, unit, initial, quiet):
        self.iterable, self.desc, self.total, self.unit = iterable, desc, total, unit
        self.n, self.postfix, self.quiet, self.closed = int(initial), "", quiet, False
        self.start = time.perf_counter()

    def __iter__(self):
        for item in self.iterable:
            yield item
            self.n += 1

    def update(self, k: int = 1) -> None:
        self.n += int(k)

    def set_postfix(self, ordered_dict=None, refresh: bool = True, **values) -> None:
        values = {**(ordered_dict or {}), **values}
        self.postfix = ", ".join(f"{k}={v}" for k, v in values.items())

    def set_postfix_str(self, s: str = "", refresh: bool = True) -> None:
        self.postfix = str(s)

    def refresh(self) -> None:
        pass

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        if self.quiet or sys.exc_info()[0] is not None:   # an error or Ctrl-C is propagating: say nothing
            return
        count = f"{self.n}/{self.total}" if self.total is not None else f"{self.n}"
        extra = f" ({self.postfix})" if self.postfix else ""
        print(f"{self.desc}: {count} {self.unit} in {time.perf_counter() - self.start:.1f} s{extra}",
              file=sys.stderr, flush=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if exc[0] is None:
            self.close()
        else:
            self.closed = True
        return False
