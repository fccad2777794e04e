"""The console table of ``visclab predict`` on many inputs: every input named whole."""

from __future__ import annotations

from rich.console import Console

from visclab.models.batch import PredictionRow
from visclab.models.batch_commands import _rows_table, _source_labels


def test_inputs_of_one_folder_are_named_by_file_and_urls_whole() -> None:
    assert _source_labels(["/d/a.avi", "/d/b.avi"]) == (["a.avi", "b.avi"], "/d")
    assert _source_labels(["/d/a.avi", "/e/a.avi"]) == (["/d/a.avi", "/e/a.avi"], None)
    urls = ["s3://bucket/a.avi", "s3://bucket/b.avi"]
    assert _source_labels(urls) == (urls, None)  # a path would fold the "//"


def test_the_table_fits_80_columns_with_each_name_whole() -> None:
    rows = [
        PredictionRow(
            source=f"/a/long/folder/of/the/lab/{name}",
            run_sha256="0" * 64,
            fluid_class="dish_soap",
            class_vote_share=0.72,
            windows=138,
            in_range="no",
            ood_distance=126.0,
            ood_threshold=38.4,
            clip_head_fluid_class="mango_juice",
            clip_head_in_range="no",
            clip_head_ood_distance=127.0,
            clip_head_ood_threshold=40.0,
        )
        for name in ("coffee_02_Masks.avi", "mango_12_Masks.avi")
    ]
    rows.append(
        PredictionRow(
            source="/a/long/folder/of/the/lab/bad.avi", run_sha256="0" * 64, error="unreadable"
        )
    )
    console = Console(width=80, record=True)
    console.print(_rows_table(rows))
    lines = console.export_text().splitlines()
    assert max(map(len, lines)) <= 80
    text = "\n".join(lines)
    for name in ("coffee_02_Masks.avi", "mango_12_Masks.avi", "bad.avi"):
        assert name in text
    assert "…" not in text and "in /a/long/folder/of/the/lab" in text
    # out of range: the class in parentheses, its vote share beside it
    assert "(dish_soap)" in text and "72%" in text and "(mango_" in text
