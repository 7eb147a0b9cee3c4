# SPDX-License-Identifier: Apache-2.0
"""The benchmark's headline plots: the splits read from the results, the PNGs, the report's links, --plots-from."""

import json
from pathlib import Path

import pytest
from cnn_fct_lab import benchmark
from cnn_fct_lab.cli import main

from cnn_fct_tracker.core.data.evaluation import COMBINED

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def metrics(hota: float, idf1: float, idsw: float) -> dict[str, float]:
    return {"HOTA": hota, "IDF1": idf1, "IDSW": idsw, "MOTA": 0.5}


def fake_sections() -> dict:
    """Return a bench's results in report.json's shape: two MOT17 sequences, two image sources, a moving camera."""
    ours, peer = metrics(0.50, 0.58, 198.0), metrics(0.48, 0.56, 224.0)
    per_sequence = {"MOT17-02-FRCNN": metrics(0.1, 0.1, 1.0), COMBINED: ours}
    images = {f"combined/{source}": {"metrics": {
        "cnn_fct skeleton": {COMBINED: metrics(0.31, 0.48, 21.0)},
        "cnn_fct +fct": {COMBINED: metrics(0.32, 0.49, 20.0)},  # an ablation row: in the tables, not the plot
        "cnn_fct full (+fct+pso+memory+cnn)": {COMBINED: metrics(0.37, 0.60, 16.0)},
        "boxmot_bytetrack": {COMBINED: metrics(0.40, 0.52, 50.0)}}} for source in ("public", "yolox_nano")}
    images["PETS09-S2L1/public"] = {"metrics": {"cnn_fct skeleton": {"PETS09-S2L1": metrics(0.9, 0.9, 0.0)}}}
    return {"detections_only": {"metrics": {"cnn_fct (ours)": per_sequence,
                                            "boxmot_bytetrack": {"MOT17-02-FRCNN": peer, COMBINED: peer}}},
            "image_pipeline": images,
            "moving_camera": {"metrics": {"cnn_fct skeleton": {COMBINED: metrics(0.49, 0.54, 48.0)},
                                          "cnn_fct +cmc": {COMBINED: metrics(0.64, 0.80, 14.0)}},
                              "scenes": ["MOVING-1", "MOVING-2", "MOVING-3"]}}


def test_the_splits_take_the_combined_scores_and_our_plotted_rows():
    splits = benchmark.headline_splits(fake_sections())
    assert list(splits) == ["plot_mot17_public", "plot_images_combined", "plot_moving_camera"]
    _, mot17 = splits["plot_mot17_public"]
    assert mot17["public FRCNN"]["cnn_fct (ours)"]["HOTA"] == 0.50  # COMBINED, not the first sequence
    _, images = splits["plot_images_combined"]
    assert list(images) == ["public", "yolox_nano"]  # the per-sequence entries are not a split
    assert list(images["public"]) == ["cnn_fct skeleton", "cnn_fct full (+fct+pso+memory+cnn)", "boxmot_bytetrack"]
    title, moving = splits["plot_moving_camera"]
    assert "3 scenes" in title and moving["synthetic"]["cnn_fct +cmc"]["IDSW"] == 14.0


def test_missing_sections_give_no_split():
    assert benchmark.headline_splits({"speed": {}}) == {}
    assert benchmark.write_headline_plots({}, Path("unused")) == ("", [])


def test_plots_are_pngs_beside_the_report_and_linked(tmp_path):
    text, paths = benchmark.write_headline_plots(fake_sections(), tmp_path, "From a fake run.")
    assert [p.name for p in paths] == ["plot_mot17_public.png", "plot_images_combined.png", "plot_moving_camera.png"]
    for path in paths:
        assert path.parent == tmp_path and path.stat().st_size > 10_000
        assert path.read_bytes()[:8] == PNG_SIGNATURE
        assert f"]({path.name})" in text
    assert text.startswith(benchmark.PLOTS_BEGIN) and text.rstrip().endswith(benchmark.PLOTS_END)
    assert "From a fake run." in text


def test_the_plots_section_goes_after_the_header_and_is_replaced_in_place():
    report = "# bench\n\nCommand: x\n\n#### MOT17\n\n| a |\n"
    first = benchmark.replace_plots_section(report, f"{benchmark.PLOTS_BEGIN}\nold\n{benchmark.PLOTS_END}\n")
    assert first.index("old") < first.index("#### MOT17") and first.startswith("# bench\n\nCommand: x\n\n")
    second = benchmark.replace_plots_section(first, f"{benchmark.PLOTS_BEGIN}\nnew\n{benchmark.PLOTS_END}\n")
    assert "old" not in second and second.count(benchmark.PLOTS_BEGIN) == 1
    assert second.replace("new", "old") == first


def test_plots_from_a_saved_report_use_the_latest_rerun_and_update_its_markdown(tmp_path):
    stale = fake_sections()
    newer = fake_sections()["detections_only"]
    newer["metrics"]["cnn_fct (ours)"][COMBINED] = metrics(0.55, 0.60, 150.0)
    (tmp_path / "r.json").write_text(json.dumps({**stale, "rerun_abc": {"detections_only": newer}}))
    (tmp_path / "r.md").write_text("# bench\n\nheader\n\n#### MOT17\n\ntable\n")
    sections, origin = benchmark.latest_sections(json.loads((tmp_path / "r.json").read_text()))
    assert origin == {"detections_only": "rerun_abc", "image_pipeline": "top level", "moving_camera": "top level"}
    assert sections["detections_only"]["metrics"]["cnn_fct (ours)"][COMBINED]["HOTA"] == 0.55
    assert main(["bench", "--plots-from", str(tmp_path / "r.json")]) == 0
    markdown = (tmp_path / "r.md").read_text()
    assert "](plot_mot17_public.png)" in markdown and "detections_only (rerun_abc)" in markdown
    assert markdown.endswith("#### MOT17\n\ntable\n") and (tmp_path / "plot_moving_camera.png").is_file()
    assert main(["bench", "--plots-from", str(tmp_path / "r.json")]) == 0  # again: replaced, not added
    assert (tmp_path / "r.md").read_text() == markdown


@pytest.mark.parametrize("content, message", [("{not json", "not JSON"),
                                              (json.dumps({"speed": {}}), "none of the sections"),
                                              (json.dumps({"detections_only": {"rows": []}}), "lacks its metrics")])
def test_a_bad_saved_report_is_exit_2_naming_it(tmp_path, capsys, content, message):
    (tmp_path / "r.json").write_text(content)
    (tmp_path / "r.md").write_text("# bench\n")
    assert main(["bench", "--plots-from", str(tmp_path / "r.json")]) == 2
    err = capsys.readouterr().err
    assert str(tmp_path / "r.json") in err and message in err and "Traceback" not in err
    assert (tmp_path / "r.md").read_text() == "# bench\n"


def test_plots_from_needs_the_markdown_beside_it(tmp_path, capsys):
    (tmp_path / "r.json").write_text(json.dumps(fake_sections()))
    assert main(["bench", "--plots-from", str(tmp_path / "r.json")]) == 2
    assert "r.md" in capsys.readouterr().err


def test_a_bench_run_links_its_plots_from_its_report(tmp_path):
    """The moving-camera section alone on short scenes: its plot is written and linked from report.md."""
    from cnn_fct_tracker.core.tracking.tracker import TrackerConfig

    report = benchmark.run_benchmark(tmp_path / "no_shared", tmp_path / "out", None, TrackerConfig(),
                                     image_frames=12, sections=("cmc",))
    text = report.read_text()
    assert "](plot_moving_camera.png)" in text
    assert text.index(benchmark.PLOTS_BEGIN) < text.index("#### Moving camera")
    assert (tmp_path / "out" / "plot_moving_camera.png").read_bytes()[:8] == PNG_SIGNATURE
