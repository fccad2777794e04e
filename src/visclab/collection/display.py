"""What the operator sees: a rich live panel on a terminal, plain lines elsewhere (CI).

The panel shows episode i/N, the sample, the phase, the measured fps and state rate and
the dropped frames; a summary table closes the session.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import TYPE_CHECKING

from rich.console import Console
from rich.live import Live
from rich.table import Table

from visclab.collection.episode import EpisodeOutcome, EpisodeStats

if TYPE_CHECKING:
    from visclab.formats.session_record import EpisodeEntry

_LINE_PHASES = ("record_start", "grasp_closed", "push_end", "record_end", "fault", "aborted")
STATUS_STYLE = {
    "recorded": "green",
    "failed": "red",
    "aborted": "yellow",
    "discarded": "magenta",
    "pending": "dim",
}


class SessionDisplay:
    """Args:
    console: where to draw; a non-terminal console gets plain lines.
    total: episodes planned in this run.
    """

    def __init__(self, console: Console, total: int) -> None:
        self.console = console
        self.total = total
        self.interactive = console.is_terminal
        self._live: Live | None = None
        self._header = ""
        self._last_draw_s = 0.0
        self._detail = ""

    # -- per episode ------------------------------------------------------------------------

    def start_episode(self, number: int, stem: str, description: str) -> None:
        self._header = f"[{number}/{self.total}] {stem} — {description}"
        self._detail = ""
        if self.interactive:
            self._live = Live(
                self._panel(EpisodeStats()),
                console=self.console,
                refresh_per_second=4,
                transient=True,
            )
            self._live.start()
        else:
            self.console.print(self._header, markup=False, highlight=False)

    def phase(self, name: str, detail: str = "") -> None:
        self._detail = f"{name}: {detail}" if detail else name
        if not self.interactive and name in _LINE_PHASES:
            self.console.print(f"    {self._detail}", markup=False, highlight=False)

    def tick(self, stats: EpisodeStats) -> None:
        if self._live is None:
            return
        now_s = time.monotonic()
        if now_s - self._last_draw_s < 0.25:
            return
        self._last_draw_s = now_s
        self._live.update(self._panel(stats))

    def end_episode(self, stem: str, outcome: EpisodeOutcome) -> None:
        if self._live is not None:
            self._live.stop()
            self._live = None
        s = outcome.stats
        style = STATUS_STYLE.get(outcome.status, "")
        line = (
            f"{stem}: [{style}]{outcome.status}[/{style}] — {s.frames} frames, "
            f"{s.frames_dropped} dropped, {s.states} states, {s.duration_s:.1f} s"
        )
        if outcome.reason:
            line += f" — {outcome.reason}"
        self.console.print(line, highlight=False)

    def _panel(self, stats: EpisodeStats) -> Table:
        grid = Table.grid(padding=(0, 2))
        grid.add_column(style="bold")
        grid.add_column()
        grid.add_row("episode", self._header)
        grid.add_row("phase", f"{stats.phase}  ({self._detail})" if self._detail else stats.phase)
        grid.add_row("time", f"{stats.duration_s:6.2f} s")
        grid.add_row("camera", f"{stats.frames} frames, {stats.fps:5.1f} fps")
        drops = f"[red]{stats.frames_dropped}[/red]" if stats.frames_dropped else "0"
        grid.add_row("dropped", drops)
        grid.add_row("state", f"{stats.states} samples, {stats.state_rate_hz:5.1f} Hz")
        return grid

    def close(self) -> None:
        if self._live is not None:
            self._live.stop()
            self._live = None

    # -- end of session ---------------------------------------------------------------------

    def summary(self, session_id: str, entries: Sequence[EpisodeEntry]) -> None:
        table = Table(title=f"session {session_id}")
        estimates = any(e.live_estimate is not None for e in entries)
        columns = ("episode", "status", "frames", "dropped", "duration", "qa", "note")
        for column in columns + (("live estimate",) if estimates else ()):
            table.add_column(column)
        counts: dict[str, int] = {}
        for entry in entries:
            summary = entry.summary
            status = entry.status.value
            counts[status] = counts.get(status, 0) + 1
            style = STATUS_STYLE.get(status, "")
            table.add_row(
                entry.stem,
                f"[{style}]{status}[/{style}]",
                "" if summary is None or summary.frames is None else str(summary.frames),
                ""
                if summary is None or summary.dropped_frames is None
                else str(summary.dropped_frames),
                ""
                if summary is None or summary.duration_s is None
                else f"{summary.duration_s:.1f} s",
                (summary.qa or "") if summary is not None else "",
                entry.reason or "",
                *(
                    (entry.live_estimate.short() if entry.live_estimate else "",)
                    if estimates
                    else ()
                ),
            )
        self.console.print(table)
        self.console.print(
            ", ".join(f"{n} {status}" for status, n in sorted(counts.items())), highlight=False
        )
