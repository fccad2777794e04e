"""The stock protocols shipped with visclab (package data ``visclab/protocols/*.yaml``).

In a checkout ``src/visclab/protocols`` points at the repository's ``protocols/`` folder,
so ``visclab record protocols/smoke.yaml`` and ``visclab record smoke`` read the same file;
an installed ``visclab`` takes the name alone.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

from visclab.atomic_file import write_text_atomic
from visclab.errors import VisclabError


class StockProtocolError(VisclabError):
    """An unknown stock protocol name, or a copy that would overwrite a file."""


def stock_protocols_dir() -> Path:
    """The folder holding the stock protocol files (inside the installed package)."""
    return Path(str(files("visclab") / "protocols"))


def stock_protocols() -> dict[str, Path]:
    """Stock protocol name (file stem) → its file, sorted by name."""
    return {p.stem: p for p in sorted(stock_protocols_dir().glob("*.yaml"))}


def stock_protocol(name: str) -> Path:
    """The file of stock protocol ``name`` (``smoke`` or ``smoke.yaml``).

    Raises:
        StockProtocolError: no stock protocol of that name.
    """
    known = stock_protocols()
    path = known.get(name.removesuffix(".yaml"))
    if path is None:
        raise StockProtocolError(
            f"no stock protocol {name!r}; the stock protocols are: {', '.join(known)}"
        )
    return path


def resolve_protocol(argument: str | Path) -> Path:
    """The protocol file a command-line argument names: a file that exists wins, else the
    stock protocol of that name (``smoke``), so an installed ``visclab`` needs no checkout.

    Raises:
        StockProtocolError: neither a file nor a stock protocol name (the message lists them).
    """
    path = Path(argument)
    try:
        if path.exists():
            return path
    except OSError:  # a path the system refuses (a name too long...): the reader says why
        return path
    known = stock_protocols()
    name = str(argument).removesuffix(".yaml")
    if name in known:
        return known[name]
    raise StockProtocolError(
        f"{argument} is neither a protocol file nor a stock protocol; the stock protocols "
        f"are: {', '.join(known)} (e.g. `visclab record smoke`; `visclab protocols` lists "
        "them, `visclab protocols NAME --out FILE` copies one out to edit)"
    )


def copy_stock_protocol(name: str, destination: Path) -> Path:
    """Copy stock protocol ``name`` to ``destination`` (a file, or a folder to put it in).

    Raises:
        StockProtocolError: unknown name, or the target exists (never overwritten).
        FileWriteError: the destination cannot be written.
    """
    source = stock_protocol(name)
    target = destination / source.name if destination.is_dir() else destination
    if target.exists():
        raise StockProtocolError(f"{target} already exists; not overwriting it")
    write_text_atomic(target, source.read_text(encoding="utf-8"))
    return target
