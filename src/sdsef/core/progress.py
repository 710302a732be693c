"""The one progress bar of sdsef: tqdm on stderr when asked for, else nothing."""

from __future__ import annotations

import sys

__all__ = ["Progress"]


class Progress:
    """A tqdm bar over ``total`` units when ``enabled`` (tqdm is imported only then), else a no-op.

    Args:
        leave: keep the finished bar on screen (a benchmark's bar over shapes)
            or clear it (a fit's bar over steps, which a caller's output follows).
    """

    def __init__(self, enabled: bool, total: int, desc: str, unit: str = "step", leave: bool = False):
        self._bar = None
        if enabled:
            from tqdm.auto import tqdm

            self._bar = tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, leave=leave)

    def update(self, n: int = 1, status: str | None = None) -> None:
        """Advance by ``n`` units, showing ``status`` (e.g. the loss) beside the bar."""
        if self._bar is not None:
            if status is not None:
                self._bar.set_postfix_str(status)
            self._bar.update(n)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
