"""Progress lines on stderr for the commands that take more than a couple of seconds.

One place decides when a progress line is shown: only when stderr is a terminal, never with
``--json`` and never when ``$AUTOPILOT_NO_PROGRESS`` is set, so logs, pipes and tests see
nothing from here. The drawing is done by ``tqdm`` (a carriage-return line that is erased
when the work is done).

* :func:`bar` -- a counted loop (controllers of ``compare``, runs of ``sweep``, figures of
  ``plot``).
* :func:`activity` -- one long call whose progress is unknown from outside (``sim``): the line
  shows what is running and the elapsed wall time, refreshed by a small thread.
"""

from __future__ import annotations

import os
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from typing import IO, Any

from tqdm import tqdm

#: seconds between refreshes of an :func:`activity` line
REFRESH_S = 0.5


def enabled(json_mode: bool = False, stream: IO[str] | None = None) -> bool:
    """True if a progress line should be drawn on ``stream`` (default stderr)."""
    s = stream if stream is not None else sys.stderr
    if json_mode or os.environ.get("AUTOPILOT_NO_PROGRESS"):
        return False
    try:
        return bool(s.isatty())
    except (AttributeError, ValueError):
        return False


def bar(
    total: int | None, desc: str, *, show: bool, unit: str = "it", stream: IO[str] | None = None
) -> tqdm:
    """A tqdm counter on stderr (a silent no-op object when ``show`` is False).

    Use as a context manager; ``.update(n)``, ``.set_postfix_str(s)``, ``.write(line)``.
    """
    return tqdm(
        total=total,
        desc=desc,
        unit=unit,
        file=stream if stream is not None else sys.stderr,
        disable=not show,
        leave=False,
    )


def write(line: str, pbar: tqdm | None = None, stream: IO[str] | None = None) -> None:
    """Print ``line`` on stderr without breaking a progress line that may be drawn."""
    s = stream if stream is not None else sys.stderr
    if pbar is not None and not pbar.disable:
        pbar.write(line, file=s)
    else:
        print(line, file=s, flush=True)


@contextmanager
def activity(desc: str, *, show: bool, stream: IO[str] | None = None) -> Iterator[Any]:
    """A ``desc: 12s`` line on stderr for the duration of the ``with`` block.

    Yields the tqdm object (its ``set_description_str`` changes the text).
    """
    pbar = tqdm(
        total=None,
        desc=desc,
        file=stream if stream is not None else sys.stderr,
        disable=not show,
        leave=False,
        bar_format="{desc}: {elapsed}",
    )
    done = threading.Event()
    ticker = None
    if show:

        def tick() -> None:
            while not done.wait(REFRESH_S):
                pbar.refresh()

        ticker = threading.Thread(target=tick, name="progress", daemon=True)
        ticker.start()
    try:
        yield pbar
    finally:
        done.set()
        if ticker is not None:
            ticker.join(2 * REFRESH_S)
        pbar.close()


__all__ = ["REFRESH_S", "activity", "bar", "enabled", "write"]
