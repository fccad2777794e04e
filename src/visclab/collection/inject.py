"""``visclab record --inject KIND[@SAMPLE[:REP]]``: faults added to the protocol's
``sim_faults:`` list, so the session's protocol (and its hash) says what was injected."""

from __future__ import annotations

import yaml

from visclab.collection.errors import CollectionError
from visclab.formats.protocol import Protocol, parse_protocol
from visclab.formats.sim_faults import parse_inject


def with_injected_faults(
    protocol: Protocol, specs: list[str], source: str, repetitions: int | None = None
) -> Protocol:
    """The protocol with each ``--inject`` spec appended to ``sim_faults``.

    ``repetitions``: the repetitions the session plans (``--repetitions``; default the
    protocol's): a fault on one beyond them would never happen, so it is refused.

    Raises:
        CollectionError: an unknown fault kind, a malformed spec, an unknown sample or a
            repetition that is not planned.
    """
    planned = protocol.repetitions if repetitions is None else repetitions

    if not specs:
        return protocol
    faults = []
    for spec in specs:
        try:
            fault = parse_inject(spec)
        except ValueError as error:
            raise CollectionError(f"--inject {spec}: {error}") from None
        if fault.sample is not None:
            protocol.sample(fault.sample)  # an unknown sample is refused here
        beyond = [r for r in fault.repetitions or [] if r >= planned]
        if beyond:
            raise CollectionError(
                f"--inject {spec}: repetition {beyond[0]} is not planned (the session records "
                f"repetitions 0 to {planned - 1}); the fault would never happen"
            )
        faults.append(fault.model_dump(mode="json", exclude_none=True))
    data = yaml.safe_load(protocol.yaml_text)
    data["sim_faults"] = [*data.get("sim_faults", []), *faults]
    text = yaml.safe_dump(data, sort_keys=False)
    return parse_protocol(text, f"{source} with --inject")
