"""``sessions/<id>/session.json``: what a session planned and what became of each episode.

Layout of a session folder::

    sessions/<id>/session.json        this manifest
    sessions/<id>/protocol.yaml       the protocol text the session records (hash inside)
    sessions/<id>/episodes/<sample>_<rep>.mcap
    sessions/<id>/episodes/attic/     logs of failed / aborted / discarded attempts
    sessions/<id>/.lock, .reserve     the recorder's lock and its disk-space reserve

Each planned episode has a status: ``pending`` (not recorded yet), ``recorded``,
``failed`` (with the reason), ``aborted`` (Ctrl-C) or ``discarded`` (the operator threw it
away). Every earlier attempt stays listed under ``attempts``.

The document is the pydantic record :class:`SessionRecord`; :class:`SessionManifest`
ties it to its folder and is the only code that reads or writes the file. Loading
validates everything: types (strictly: ``"3"`` is not a repetition), finite numbers, known
statuses, and every path, which must stay inside the session folder (an edited file
naming ``/etc/passwd`` or ``../other`` is refused, never followed). A rejection is one
:class:`SessionManifestError` naming the file, the field and the value. The file is
rewritten atomically (:mod:`visclab.atomic_file`) after every status change.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from datetime import UTC, datetime
from enum import StrEnum
from pathlib import Path, PurePosixPath
from typing import Annotated, Literal

from pydantic import (
    AfterValidator,
    ConfigDict,
    Field,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_validator,
)

from visclab.atomic_file import DiskFullError, FileWriteError, make_dirs, write_text_atomic
from visclab.documents import MANIFEST_MAX_BYTES, DocumentError, load_json, read_text
from visclab.formats.base import StrictRecord, record_problem
from visclab.formats.errors import FormatError
from visclab.formats.protocol import Protocol, parse_protocol
from visclab.formats.range_verdict import RangeVerdict

MANIFEST_NAME = "session.json"
PROTOCOL_COPY_NAME = "protocol.yaml"
EPISODES_DIR = "episodes"
ATTIC_DIR = "attic"
RESERVE_NAME = ".reserve"
MANIFEST_FORMAT = "visclab.session"
MANIFEST_VERSION = 1
NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,127}")
"""Session ids and episode stems: one path component, no newline (matched in full)."""


class EpisodeStatus(StrEnum):
    PENDING = "pending"
    RECORDED = "recorded"
    FAILED = "failed"
    ABORTED = "aborted"
    DISCARDED = "discarded"


STATUSES = tuple(s.value for s in EpisodeStatus)
TO_RECORD = frozenset(
    {EpisodeStatus.PENDING, EpisodeStatus.FAILED, EpisodeStatus.ABORTED, EpisodeStatus.DISCARDED}
)
EXCLUDED_FROM_DATASETS = frozenset({EpisodeStatus.ABORTED, EpisodeStatus.DISCARDED})


@dataclass(frozen=True, slots=True)
class PlannedEpisode:
    """One episode a session plans: a sample and its 0-based repetition."""

    sample: str
    repetition: int  # 0-based

    @property
    def stem(self) -> str:
        """File stem: ``<sample>_<rep>`` with the repetition zero-padded to 3 digits."""
        return f"{self.sample}_{self.repetition:03d}"


class SessionManifestError(FormatError):
    """``session.json`` is missing, unreadable or invalid (names file, field and value)."""


def is_valid_name(name: str) -> bool:
    """A session id or episode stem: letters, digits, ``_ - .``; the whole string."""
    return NAME_PATTERN.fullmatch(name) is not None


def _inside_relative_path(value: str) -> str:
    """A relative POSIX path that cannot leave its folder (no ``..``, not absolute)."""
    path = PurePosixPath(value)
    if (
        not value
        or path.is_absolute()
        or ".." in path.parts
        or "\\" in value
        or "\x00" in value
        or "\n" in value
    ):
        raise ValueError("must be a relative path inside the session folder")
    return value


def _valid_name(value: str) -> str:
    if not is_valid_name(value):
        raise ValueError("must be letters, digits, '_', '-' or '.' (one path component)")
    return value


InsidePath = Annotated[str, AfterValidator(_inside_relative_path)]
Name = Annotated[str, AfterValidator(_valid_name)]
Count = Annotated[int, Field(ge=0)]


class _Record(StrictRecord):
    model_config = ConfigDict(validate_assignment=True)


class EpisodeLogSummary(_Record):
    """What ``inspect_log`` said of the episode's log (or why it could not say)."""

    frames: Count | None = None
    fps: float | None = None
    dropped_frames: Count | None = None
    dropped_frame_events: Count | None = None
    duration_s: float | None = None
    state_samples: Count | None = None
    state_rate_hz: float | None = None
    file_bytes: Count | None = None
    tail_sha256: Annotated[str, Field(pattern=r"^[0-9a-f]{64}$")] | None = None
    """sha256 of the log's last 64 KiB (``session_files.log_tail_sha256``): for a closed
    MCAP its summary and footer (every chunk's offset and time range, the message counts),
    which a resume compares with the log on disk; None in sessions recorded before."""
    truncated: bool | None = None
    log_status: str | None = None
    event_times_s: dict[str, float] = Field(default_factory=dict)
    warnings: list[str] = Field(default_factory=list)
    error: str | None = None
    qa: str | None = None
    """The QA verdict written at close, e.g. ``fail (grasp.slip)``; None: not checked."""


class Attempt(_Record):
    """An earlier attempt of an episode, moved to the attic before the redo."""

    status: EpisodeStatus
    reason: str | None = None
    file: InsidePath | None = None
    updated: str


class LiveEstimateRecord(_Record):
    """What ``record --live --model RUN`` estimated for the episode. The final answer is
    ``visclab predict``'s on the episode's log (same frames, processing and heads),
    computed at ``settle_end`` from the frames the log holds; ``complete`` is False when
    there is none (``error`` says why)."""

    run: str
    windows: Count
    frames_skipped: Count
    """Frames the provisional live plots skipped (none entered a window; the final answer
    reads every logged frame)."""
    answer: str | None = None
    """The final answer: a class, or a viscosity such as ``12.3 cP``."""
    answer_head: Literal["clip head", "windows"] | None = None
    """Which head gave it: the run's clip head (one call per video) when it made a call,
    else the windows (the paper's majority vote, or the mean viscosity)."""
    fluid_class: str | None = None  # the window vote
    class_vote_share: Annotated[float, Field(ge=0, le=1)] | None = None
    class_probabilities: dict[str, float] | None = None  # mean over the windows
    viscosity_cp: float | None = None  # mean over the windows
    viscosity_std_cp: float | None = None
    clip_head_fluid_class: str | None = None
    clip_head_viscosity_cp: float | None = None
    clip_head_skipped: str | None = None
    in_range: str | None = None
    """The window heads' training-range verdict (``yes``, ``no``, or why it is unknown,
    as ``visclab predict``'s table says it); None in older files."""
    ood_distance: float | None = None
    ood_threshold: float | None = None
    clip_head_in_range: str | None = None
    clip_head_ood_distance: float | None = None
    clip_head_ood_threshold: float | None = None
    complete: bool = True
    error: str | None = None

    @property
    def answer_range(self) -> str | None:
        """The final answer's training-range verdict in words (None: none recorded)."""
        if self.answer_head == "clip head":
            columns = (self.clip_head_in_range, self.clip_head_ood_distance)
            threshold = self.clip_head_ood_threshold
        else:
            columns, threshold = (self.in_range, self.ood_distance), self.ood_threshold
        verdict = RangeVerdict.from_columns(*columns, threshold)
        return None if verdict is None else verdict.text()

    def short(self) -> str:
        if not self.complete:
            return f"none ({self.error or 'no final answer'})"
        parts = [f"{self.answer} ({self.answer_head})"] if self.answer is not None else []
        if parts and self.answer_range is not None:
            if self.answer_range.startswith("outside"):
                parts = [f"{self.answer} ({self.answer_head}), not a sound answer"]
            parts.append(self.answer_range)
        if self.fluid_class is not None and self.class_vote_share is not None:
            parts.append(f"vote {self.fluid_class} {self.class_vote_share:.0%}")
        if self.viscosity_cp is not None and self.answer_head != "windows":
            parts.append(f"windows {self.viscosity_cp:.3g} ± {self.viscosity_std_cp or 0:.2g} cP")
        return ", ".join(parts) or "none"


class EpisodeEntry(_Record):
    stem: Name
    sample: str
    repetition: Count
    status: EpisodeStatus
    file: InsidePath
    reason: str | None = None
    summary: EpisodeLogSummary | None = None
    live_estimate: LiveEstimateRecord | None = None
    """Set by ``record --live --model``; absent in older files (they still load)."""
    attempts: list[Attempt] = Field(default_factory=list)
    updated: str

    @field_validator("file")
    @classmethod
    def _this_episodes_log(cls, file: str, info: ValidationInfo) -> str:
        """Only the episode's own log: never the protocol copy, the manifest or another
        episode's log (a resume moves and writes this path)."""
        stem = info.data.get("stem")
        if stem is not None and file != episode_file(stem):
            raise ValueError(f"is not the log of {stem}: it must be {episode_file(stem)!r}")
        return file

    @field_validator("attempts")
    @classmethod
    def _this_episodes_attempts(cls, attempts: list[Attempt], info: ValidationInfo) -> list:
        """An earlier attempt's file is in the attic and named after the episode."""
        stem = info.data.get("stem")
        prefix = f"{EPISODES_DIR}/{ATTIC_DIR}/{stem}.attempt"
        for attempt in attempts:
            name = attempt.file
            if (
                stem is not None
                and name is not None
                and not (name.startswith(prefix) and "/" not in name[len(prefix) :])
            ):
                raise ValueError(f"file {name!r} is not an attempt of {stem}: it must be {prefix}…")
        return attempts

    @property
    def planned(self) -> PlannedEpisode:
        return PlannedEpisode(self.sample, self.repetition)


def episode_file(stem: str) -> str:
    """The one path (relative to the session folder) an episode's log may have."""
    return f"{EPISODES_DIR}/{stem}.mcap"


class ProtocolRef(_Record):
    name: str
    sha256: Annotated[str, Field(pattern=r"^[0-9a-f]{64}$")]
    file: Literal["protocol.yaml"] = PROTOCOL_COPY_NAME


class RunRecord(_Record):
    """One ``visclab record`` invocation on the session."""

    started: str
    robot: str
    camera: str
    fast: bool
    episodes_to_record: Count
    software_version: str
    finished: str | None = None
    statuses: dict[EpisodeStatus, Count] | None = None


class SessionRecord(_Record):
    """The whole ``session.json`` document (format ``visclab.session``, version 1)."""

    format: Literal["visclab.session"] = MANIFEST_FORMAT
    version: Literal[1] = MANIFEST_VERSION
    session_id: Name
    created: str
    updated: str
    software_version: str
    protocol: ProtocolRef
    robot: str
    camera: str
    resolution: tuple[Annotated[int, Field(ge=1)], Annotated[int, Field(ge=1)]]
    runs: list[RunRecord] = Field(default_factory=list)
    episodes: list[EpisodeEntry]

    @model_validator(mode="after")
    def _one_entry_per_episode(self) -> SessionRecord:
        stems = [entry.stem for entry in self.episodes]
        twice = sorted({stem for stem in stems if stems.count(stem) > 1})
        if twice:
            raise ValueError(f"episodes {', '.join(twice)} are listed more than once")
        return self


def _now_iso() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


class SessionManifest:
    """The manifest of one session folder: load or create, then update and save."""

    def __init__(self, session_dir: Path, record: SessionRecord) -> None:
        self.session_dir = Path(session_dir)
        self.record = record
        self.path = self.session_dir / MANIFEST_NAME

    # -- create / load ----------------------------------------------------------------------

    @classmethod
    def create(
        cls,
        session_dir: Path,
        session_id: str,
        protocol: Protocol,
        plan: list[PlannedEpisode],
        *,
        robot: str,
        camera: str,
        resolution: tuple[int, int],
        software_version: str,
    ) -> SessionManifest:
        """Create the folder, copy the protocol, write the first manifest.

        Raises:
            FormatError: the folder already holds a session (use ``--resume``) or other
                files (never written over), or it cannot be written.
        """
        if (session_dir / MANIFEST_NAME).exists():
            raise FormatError(
                f"session {session_id!r} already exists in {session_dir.parent}; continue it "
                f"with --resume {session_id} or choose another --session-id"
            )
        held = sorted(p.name for p in session_dir.iterdir()) if session_dir.is_dir() else []
        if held:  # never write over files visclab did not create (a protocol.yaml, say)
            raise FormatError(
                f"{session_dir} already exists and holds files of its own "
                f"({', '.join(held[:5])}{'…' if len(held) > 5 else ''}), not a session: "
                "choose another --session-id or --out"
            )
        now = _now_iso()
        record = SessionRecord(
            session_id=session_id,
            created=now,
            updated=now,
            software_version=software_version,
            protocol=ProtocolRef(
                name=protocol.name, sha256=protocol.sha256, file=PROTOCOL_COPY_NAME
            ),
            robot=robot,
            camera=camera,
            resolution=resolution,
            episodes=[
                EpisodeEntry(
                    stem=p.stem,
                    sample=p.sample,
                    repetition=p.repetition,
                    status=EpisodeStatus.PENDING,
                    file=episode_file(p.stem),
                    updated=now,
                )
                for p in plan
            ],
        )
        try:
            make_dirs(session_dir / EPISODES_DIR)
            write_text_atomic(session_dir / PROTOCOL_COPY_NAME, protocol.yaml_text)
            manifest = cls(session_dir, record)
            manifest.save()
        except FileWriteError as error:
            raise FormatError(f"cannot create session {session_id}: {error}") from None
        return manifest

    @classmethod
    def load(cls, session_dir: Path) -> SessionManifest:
        """Read and validate ``session_dir/session.json``.

        Raises:
            SessionManifestError: missing, unreadable, not a session manifest of this
                version, or invalid (one message: file, field, value).
        """
        session_dir = Path(session_dir)
        path = session_dir / MANIFEST_NAME
        try:
            text = read_text(path, MANIFEST_MAX_BYTES)
        except FileNotFoundError:
            raise SessionManifestError(
                f"no session at {session_dir} ({MANIFEST_NAME} missing); check --out and the "
                "session id (folder names under --out)"
            ) from None
        except (OSError, DocumentError, RuntimeError) as error:
            raise SessionManifestError(
                f"{path} is unreadable ({error}); restore it or start anew"
            ) from None
        return cls.parse(session_dir, text)

    @classmethod
    def parse(cls, session_dir: Path, text: str) -> SessionManifest:
        """Validate ``text`` as the manifest of ``session_dir`` (see :meth:`load`)."""
        path = Path(session_dir) / MANIFEST_NAME
        try:
            raw = load_json(text, MANIFEST_MAX_BYTES)
        except DocumentError as error:
            raise SessionManifestError(
                f"{path}: {error}; restore it from a copy or start anew"
            ) from None
        if not isinstance(raw, dict):
            raise SessionManifestError(
                f"{path}: the document is a JSON {type(raw).__name__}, not an object; it is "
                "not a visclab session manifest"
            )
        if raw.get("format") != MANIFEST_FORMAT or raw.get("version") != MANIFEST_VERSION:
            raise SessionManifestError(
                f"{path} is not a visclab session manifest of version {MANIFEST_VERSION} "
                f"(format {raw.get('format')!r}, version {raw.get('version')!r})"
            )
        try:
            record = SessionRecord.model_validate_json(text, strict=True)
        except ValidationError as error:
            raise SessionManifestError(record_problem(path, error)) from None
        manifest = cls(Path(session_dir), record)
        for entry in record.episodes:  # symlinks inside the folder must not lead out either
            manifest.resolve(entry.file, f"episodes[{entry.stem}].file")
        manifest.resolve(record.protocol.file, "protocol.file")
        if len({e.stem for e in record.episodes}) != len(record.episodes):
            raise SessionManifestError(f"{path}: field episodes lists an episode stem twice")
        return manifest

    def resolve(self, relative: str, field: str = "file") -> Path:
        """``session_dir / relative``, refusing a path that resolves outside the folder.

        Raises:
            SessionManifestError: the path (after symlinks) leaves the session folder.
        """
        path = self.session_dir / relative
        try:
            inside = path.resolve().is_relative_to(self.session_dir.resolve())
        except (OSError, RuntimeError):  # a symlink loop
            inside = False
        if not inside:
            raise SessionManifestError(
                f"{self.path}: field {field} = {relative!r}: resolves outside the session "
                f"folder {self.session_dir}; refusing to follow it — fix that field"
            )
        return path

    def stored_protocol(self) -> Protocol:
        """The protocol copy kept in the session folder (hash-checked)."""
        path = self.resolve(self.record.protocol.file, "protocol.file")
        try:
            text = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as error:
            raise FormatError(f"the session's protocol copy {path} is missing: {error}") from None
        protocol = parse_protocol(text, str(path))
        if protocol.sha256 != self.record.protocol.sha256:
            raise FormatError(
                f"{path} was edited after the session started (hash differs from "
                f"{MANIFEST_NAME}); restore it or start a new session"
            )
        return protocol

    # -- queries and updates ----------------------------------------------------------------

    @property
    def session_id(self) -> str:
        return self.record.session_id

    @property
    def entries(self) -> list[EpisodeEntry]:
        return self.record.episodes

    def entry(self, stem: str) -> EpisodeEntry:
        for entry in self.entries:
            if entry.stem == stem:
                return entry
        raise KeyError(stem)

    def planned(self) -> list[PlannedEpisode]:
        return [e.planned for e in self.entries]

    def episode_path(self, stem: str) -> Path:
        return self.resolve(self.entry(stem).file, f"episodes[{stem}].file")

    def attic_dir(self) -> Path:
        return self.session_dir / EPISODES_DIR / ATTIC_DIR

    def set_status(
        self,
        stem: str,
        status: EpisodeStatus,
        *,
        reason: str | None = None,
        summary: EpisodeLogSummary | None = None,
        save: bool = True,
    ) -> None:
        entry = self.entry(stem)
        entry.status = EpisodeStatus(status)
        entry.reason = reason
        entry.summary = summary
        entry.updated = _now_iso()
        if save:
            self.save()

    def archive_attempt(self, stem: str, moved_to: Path | None) -> None:
        """Remember the current (failed/aborted/discarded) attempt before a redo."""
        entry = self.entry(stem)
        entry.attempts.append(
            Attempt(
                status=entry.status,
                reason=entry.reason,
                file=None
                if moved_to is None
                else moved_to.relative_to(self.session_dir).as_posix(),
                updated=entry.updated,
            )
        )

    def add_run(self, run: RunRecord) -> None:
        self.record.runs.append(run)
        self.save()

    def counts(self) -> dict[str, int]:
        """Episodes per status (every status present, as plain strings)."""
        counts = dict.fromkeys(STATUSES, 0)
        for entry in self.entries:
            counts[entry.status.value] += 1
        return counts

    def save(self) -> None:
        """Write the manifest atomically. On a full disk the recorder's reserve file (see
        :mod:`visclab.collection.session_files`) is given up so the status still lands.

        Raises:
            FileWriteError: the disk is full (even after the reserve), read-only...
        """
        self.record.updated = _now_iso()
        text = self.record.model_dump_json(indent=2) + "\n"
        try:
            write_text_atomic(self.path, text)
        except DiskFullError:
            reserve = self.session_dir / RESERVE_NAME
            if not reserve.exists():
                raise
            reserve.unlink()
            write_text_atomic(self.path, text)
