"""Which episodes a session records, in which order, and each episode's seed."""

from __future__ import annotations

import zlib

import numpy as np

from visclab.collection.errors import CollectionError
from visclab.formats.protocol import Protocol
from visclab.formats.session_record import PlannedEpisode


def episode_seed(protocol_seed: int, sample: str, repetition: int) -> int:
    """A seed that depends on the protocol seed, the sample and the repetition only.

    Independent of the order and of which subset is recorded, so a re-take of one episode
    reproduces the same simulated nuisances.
    """
    sequence = np.random.SeedSequence(
        [protocol_seed & 0xFFFFFFFF, zlib.crc32(sample.encode()), repetition]
    )
    return int(sequence.generate_state(1, dtype=np.uint32)[0])


def plan_episodes(
    protocol: Protocol, only: list[str] | None = None, repetitions: int | None = None
) -> list[PlannedEpisode]:
    """The planned episodes of a (possibly partial) session, in recording order.

    Raises:
        CollectionError: ``only`` is empty or names a sample the protocol lacks, or
            ``repetitions`` < 1.
    """
    if repetitions is not None and not 1 <= repetitions <= 999:
        raise CollectionError(f"--repetitions {repetitions} must be between 1 and 999")
    samples = protocol.samples
    if only is not None and not only:
        raise CollectionError(
            "--only names no sample: give one or more, comma-separated, of "
            f"{', '.join(s.name for s in samples)} (or leave --only out to record them all)"
        )
    if only:
        known = {s.name for s in samples}
        unknown = [name for name in only if name not in known]
        if unknown:
            raise CollectionError(
                f"--only names samples not in protocol {protocol.name!r}: {', '.join(unknown)} "
                f"(samples: {', '.join(s.name for s in samples)})"
            )
        samples = [s for s in samples if s.name in only]
    counts = {
        s.name: repetitions if repetitions is not None else (s.repetitions or protocol.repetitions)
        for s in samples
    }
    blocked = [PlannedEpisode(s.name, rep) for s in samples for rep in range(counts[s.name])]
    if protocol.order == "blocked":
        return blocked
    if protocol.order == "interleaved":
        most = max(counts.values())
        return [
            PlannedEpisode(s.name, rep)
            for rep in range(most)
            for s in samples
            if rep < counts[s.name]
        ]
    rng = np.random.default_rng(protocol.seed)
    return [blocked[i] for i in rng.permutation(len(blocked))]
