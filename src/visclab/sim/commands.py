"""CLI commands of the simulated lab and the fluid catalog (registered by ``visclab.cli``)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import numpy as np
import typer
from rich.console import Console
from rich.table import Table

from visclab import fluids as catalog
from visclab.atomic_file import FileWriteError, overwrite_refusal, write_bytes_atomic
from visclab.cli_bounds import SEED_MAX
from visclab.formats.protocol import DEFAULT_PUSH_DURATION_S, MAX_PUSH_DURATION_S
from visclab.sim.errors import SimError

if TYPE_CHECKING:
    import numpy as np


def fluids(
    name: Annotated[
        str | None, typer.Argument(help="a catalog fluid, or 'glycerol' (needs PERCENT)")
    ] = None,
    percent: Annotated[
        float | None, typer.Argument(help="glycerol concentration in percent (0–100)")
    ] = None,
    basis: Annotated[
        str, typer.Option("--basis", help="concentration basis: wt (mass %) or vol (volume %)")
    ] = "wt",
    temperature_c: Annotated[
        float, typer.Option("--temperature", help="sample temperature in °C")
    ] = 20.0,
) -> None:
    """List the fluid catalog, or print one fluid's viscosity (cP) and density with source.

    Examples: `visclab fluids`, `visclab fluids oil`,
    `visclab fluids glycerol 60 --basis wt --temperature 20`.
    """

    console = Console()
    if name is None:
        table = Table(title="visclab fluid catalog (paper classification set)")
        for column in ("name", "viscosity (cP)", "density (kg/m³)", "dye (BGR)", "description"):
            table.add_column(column)
        for fluid in catalog.FLUID_CLASSES.values():
            low, high = fluid.viscosity_range_cp
            span = f"{low:g}" if low == high else f"{low:g}–{high:g}"
            table.add_row(
                fluid.name, span, f"{fluid.density_kg_m3:g}", str(fluid.dye_bgr), fluid.description
            )
        console.print(table)
        console.print(
            "glycerol solutions: `visclab fluids glycerol PERCENT --basis wt|vol "
            "--temperature C` (Cheng 2008 + Volk & Kähler 2018)"
        )
        return
    if name.strip().lower() == "glycerol":
        if percent is None:
            raise catalog.FluidCatalogError(
                "glycerol needs a concentration: e.g. `visclab fluids glycerol 60 --basis wt`"
            )
        label = catalog.label_for_glycerol(percent, basis, temperature_c)  # type: ignore[arg-type]
        mass_fraction = catalog.glycerol_mass_fraction(percent, basis, temperature_c)  # type: ignore[arg-type]
        typer.echo(
            f"glycerol {percent:g} {basis} % ({100 * mass_fraction:.2f} wt %) at "
            f"{temperature_c:g} °C: viscosity {label.viscosity_cp:.4g} cP, "
            f"density {label.density_kg_m3:.1f} kg/m³"
        )
        typer.echo(f"source: {label.provenance}")
        return
    if percent is not None:
        raise catalog.FluidCatalogError(
            f"a concentration only applies to glycerol, not to {name!r}: drop {percent:g}"
        )
    fluid = catalog.fluid_class(name)
    low, high = fluid.viscosity_range_cp
    typer.echo(
        f"{fluid.name}: viscosity {low:g}–{high:g} cP (paper range; repetitions draw within "
        f"it), density {fluid.density_kg_m3:g} kg/m³, dye BGR {fluid.dye_bgr}"
    )
    if fluid.low_shear_viscosity_factor != 1.0:
        typer.echo(
            f"non-Newtonian: the simulated lab damps its sloshing as a fluid "
            f"{fluid.low_shear_viscosity_factor:g}x thicker (low-shear viscosity)"
        )
    typer.echo(f"source: {fluid.description}; visclab catalog after the paper's Table 1")


sim_app = typer.Typer(
    name="sim",
    help="The simulated lab: preview frames, compare the sloshing with the real videos.",
    no_args_is_help=True,
)


IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")


def _image_path(text: str, force: bool = False) -> Path:
    """``--out`` as a path to an image file cv2 can encode, checked before any rendering.

    Raises:
        SimError: another suffix, a folder, a folder that does not exist, or a file that
            exists (without ``force``).
    """

    path = Path(text)
    if path.suffix.lower() not in IMAGE_SUFFIXES:
        raise SimError(f"--out {path}: use a .png or .jpg file name")
    if path.is_dir():
        raise SimError(f"--out {path} is a folder: give an image file name")
    if not path.parent.is_dir():
        raise SimError(f"cannot write {path}: folder {path.parent} does not exist")
    refusal = overwrite_refusal(path, force)
    if refusal is not None:
        raise SimError(refusal)
    return path


def _write_image(path: Path, image: np.ndarray) -> None:
    """Encode ``image`` by ``path``'s suffix and write it atomically: a failure keeps
    any file already there whole.

    Raises:
        SimError: encoding failed, or the disk is full, read-only or not permitted.
    """
    # Lazy: `visclab --help` must not load cv2.
    import cv2

    encoded, data = cv2.imencode(path.suffix.lower(), image)
    if not encoded:
        raise SimError(f"cannot encode the contact sheet as {path.suffix}")
    try:
        write_bytes_atomic(path, data.tobytes())
    except FileWriteError as error:
        raise SimError(str(error)) from error


def _push_duration(value: float) -> float:
    """(0, 10] s, as a protocol's ``motion.push_duration_s`` (NaN fails the comparison);
    the lab refuses a push too fast for the arm itself."""
    if not 0.0 < value <= MAX_PUSH_DURATION_S:
        raise typer.BadParameter(
            f"{value} s is not in (0, {MAX_PUSH_DURATION_S:g}] s, the range a protocol allows"
        )
    return value


def _glycerol_percent(fluid: str) -> float:
    """The PERCENT of ``glycerol:PERCENT`` (the catalog checks its range)."""
    text = fluid.split(":", 1)[1]
    try:
        return float(text)
    except ValueError:
        raise SimError(f"--fluid {fluid}: {text!r} is not a percent, e.g. glycerol:70") from None


def _parse_resolution(text: str) -> tuple[int, int]:
    try:
        width, height = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise SimError(f"resolution {text!r} is not WIDTHxHEIGHT, e.g. 640x480") from None
    return width, height


@sim_app.command("preview")
def preview(
    out: Annotated[str, typer.Option("--out", help="PNG contact sheet to write")] = "sim.png",
    fluid: Annotated[
        str, typer.Option("--fluid", help="catalog fluid, or glycerol:PERCENT (wt %)")
    ] = "water",
    resolution: Annotated[str, typer.Option("--resolution", help="WIDTHxHEIGHT")] = "640x480",
    seed: Annotated[int, typer.Option("--seed", min=0, max=SEED_MAX)] = 0,
    repetition: Annotated[int, typer.Option("--repetition", min=0)] = 0,
    push_duration_s: Annotated[
        float,
        typer.Option(
            "--push-duration",
            callback=_push_duration,
            help=f"seconds the 0.30 m push takes (at most {MAX_PUSH_DURATION_S:g})",
        ),
    ] = DEFAULT_PUSH_DURATION_S,
    grasp_force_n: Annotated[float, typer.Option("--grasp-force")] = 60.0,
    mask: Annotated[bool, typer.Option("--mask", help="add the true fluid masks")] = False,
    force: Annotated[bool, typer.Option("--force", help="replace an existing --out image")] = False,
) -> None:
    """Render a default push (grasp, 0.30 m push, settling) as a contact sheet of frames."""
    # Lazy: `visclab --help` must not load cv2.
    import cv2

    # Lazy: `visclab --help` loads only what lists the commands.
    from visclab.sim.config import SimConfig
    from visclab.sim.lab import SimLab

    width, height = _parse_resolution(resolution)
    path = _image_path(out, force)
    rng = np.random.default_rng(seed)
    if fluid.lower().startswith("glycerol:"):
        label = catalog.label_for_glycerol(_glycerol_percent(fluid), "wt", 20.0)
        dye, fluid_class = catalog.GLYCEROL_DYE_BGR, ""
    else:
        entry = catalog.fluid_class(fluid)
        label = catalog.label_for_fluid(entry.name, rng)
        dye, fluid_class = entry.dye_bgr, entry.name
    lab = SimLab(
        SimConfig(
            width_px=width,
            height_px=height,
            seed=seed,
            repetition=repetition,
            viscosity_cp=label.viscosity_cp,
            density_kg_m3=label.density_kg_m3,
            dye_bgr=dye,
            fluid_class=fluid_class,
            start_time_ns=0,
        )
    )
    lab.command_gripper(0.0, grasp_force_n, 0.1, True)
    lab.advance_to(500_000_000)
    lab.command_linear_move((0.30, 0.0, 0.0), push_duration_s)
    push_end_s = 0.5 + push_duration_s
    times_s = [
        0.5,
        0.5 + push_duration_s / 2,
        push_end_s,
        push_end_s + 0.5,
        push_end_s + 1.5,
        push_end_s + 4.0,
    ]
    tiles = []
    for t in times_s:
        lab.advance_to(int(t * 1e9))
        image = lab.render()
        cv2.putText(image, f"t = {t:.2f} s", (10, 30), cv2.FONT_HERSHEY_SIMPLEX, 0.8, (0, 0, 0), 2)
        if mask:
            truth = lab.true_fluid_mask().astype(np.uint8) * 255
            image = np.concatenate([image, cv2.cvtColor(truth, cv2.COLOR_GRAY2BGR)], axis=1)
        tiles.append(image)
    sheet = np.concatenate(
        [np.concatenate(tiles[i : i + 2], axis=1) for i in range(0, len(tiles), 2)], axis=0
    )
    _write_image(path, sheet)
    typer.echo(
        f"wrote {path} ({len(times_s)} frames, {fluid} at {label.viscosity_cp:.3g} cP, "
        f"slip {1000 * lab.slip_m():.1f} mm, grasped {lab.robot_state().grasped})"
    )


@sim_app.command("calibrate")
def calibrate(
    videos: Annotated[
        str, typer.Argument(help="folder with the five real *_Masks.avi videos")
    ] = "../shared/data/vid2visc-masks",
) -> None:
    """Measure the real mask videos and the sim's default push of the same fluids."""

    # Lazy: `visclab --help` must not load cv2 or pymunk.
    from visclab.sim.calibration import (
        ASYMMETRY_TOLERANCE,
        EXEMPT_RATIO_GUARD_FACTOR,
        RATIO_TOLERANCE_FACTOR,
        compare_asymmetry,
        compare_with_real,
        glycerol_asymmetry_percent,
        real_asymmetry_percent,
    )

    folder = Path(videos)
    if not folder.is_dir():
        raise SimError(f"mask video folder {folder} not found: pass the folder as VIDEOS")
    rows = compare_with_real(folder)
    table = Table(title="sloshing: real mask videos vs the simulated lab")
    for column in (
        "fluid",
        "sim cP",
        "f real",
        "f sim",
        "late/early real",
        "late/early sim",
        "result",
    ):
        table.add_column(column)

    def hz(value: float) -> str:
        return "still" if value != value else f"{value:.3f} Hz"

    for row in rows:
        verdict = "pass" if row.passes else "FAIL"
        table.add_row(
            row.fluid,
            f"{row.viscosity_cp:g}",
            hz(row.real.frequency_hz),
            hz(row.sim.frequency_hz),
            f"{row.real.late_early_ratio:.3f}",
            f"{row.sim.late_early_ratio:.3f}",
            verdict if row.ratio_checked else f"{verdict}*",
        )
    table.caption = (
        f"* late/early only guarded (within {EXEMPT_RATIO_GUARD_FACTOR:g}×, not "
        f"{RATIO_TOLERANCE_FACTOR:g}×): see docs/sim.md in visclab's source repository"
    )
    console = Console()
    console.print(table)

    real = real_asymmetry_percent(folder)
    asymmetry = Table(
        title="surface asymmetry, frames 0–49 after the push: std of right-half minus "
        f"left-half height, % of the strip (tolerance ±{ASYMMETRY_TOLERANCE:.0%})"
    )
    for column in ("fluid", "sim cP", "real %", "sim %", "error", "result"):
        asymmetry.add_column(column)
    for item in compare_asymmetry(real):
        asymmetry.add_row(
            item.fluid,
            f"{item.viscosity_cp:g}",
            f"{item.real_percent:.2f}",
            f"{item.sim_percent:.2f}",
            f"{item.relative_error:+.0%}",
            "ok" if item.passes else "OFF",
        )
    console.print(asymmetry)
    levels = Table(title="surface asymmetry of the glycerol regression levels (sim, 20 °C)")
    for column in ("wt %", "cP", "sim %"):
        levels.add_column(column)
    for percent, viscosity, value in glycerol_asymmetry_percent():
        levels.add_row(f"{percent:g}", f"{viscosity:.3g}", f"{value:.2f}")
    console.print(levels)
    _print_class_overlap(console)


def _print_class_overlap(console) -> None:
    """Where the classification fluids' ranges meet (``visclab.sim.class_overlap``)."""
    # Lazy: `visclab --help` must not load cv2 or pymunk.
    from visclab.sim.class_overlap import OVERLAP_ZONES, SEPARABLE_D_PRIME, zone_edge_separation

    zones = Table(
        title="where the classification classes meet: separation d′ of the surface motion "
        f"(frames 0–49, 50–99; demo nuisances) from the neighbour; < {SEPARABLE_D_PRIME:g} "
        "inside a zone"
    )
    for column in ("fluid", "zone cP", "share of draws", "neighbour", "d′ at the zone's edge"):
        zones.add_column(column)
    for zone in OVERLAP_ZONES:
        zones.add_row(
            zone.fluid,
            f"{zone.low_cp:g}–{zone.high_cp:g}",
            f"{zone.share_of_draws:.0%}",
            f"{zone.neighbour} at {zone.neighbour_cp:g} cP",
            f"{zone_edge_separation(zone, zone.edge_cp):.2f}",
        )
    console.print(zones)


def register(app: typer.Typer) -> None:
    """Add this subpackage's commands to ``app``."""
    app.command("fluids")(fluids)
    app.add_typer(sim_app, name="sim")
