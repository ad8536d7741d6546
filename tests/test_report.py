"""``telehaptic report``: every thesis figure as a valid PNG, report.md linking only files
that exist, its tables carrying the thesis's values beside ours.

One short report (1.5 s cases, 1 s open-loop runs, a study of 1 user per group censored at
3 s) is made through the real command in process, over a previous report in its folder; a
spy keeps the data it computed so other tests can redraw from it.
"""

from __future__ import annotations

import dataclasses
import json
import re
import struct
from pathlib import Path

import numpy as np
import pytest

from telehaptic_mj.cli import main
from telehaptic_mj.cli.progress import Progress
from telehaptic_mj.experiments import report as runs
from telehaptic_mj.outputs import figures, report, report_tables

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
THESIS_FIGURES = (
    "Figure 3.10", "Figure 3.11", "Figure 4.18", "Figure 4.19", "Figure 4.20", "Figure 4.21",
    "Figure 4.22", "Figure 4.23", "Figure 4.24", "Figure 5.2", "Figure 5.3", "Figure 5.4",
    "Figures 5.6–5.8", "Figure 5.9", "Figure 5.10", "Figure 5.12", "Figure 5.13",
    "Figure 5.14",
)
IMAGE = re.compile(r"!\[([^\]]*)\]\(([^)\s]+)\)")
LINK = re.compile(r"(?<!!)\[[^\]]*\]\(([^)\s]+)\)")


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    """Run ``telehaptic report`` once, into a folder that holds a previous report (its
    report.md and a figure the new report does not make); keep its folder, the folder it
    sits in, its output, data and progress calls."""
    parent = tmp_path_factory.mktemp("report")
    out = parent / "rep"
    out.mkdir()
    (out / "report.md").write_text("old report\n")
    (out / "fig_stale.png").write_bytes(b"old")
    kept: dict = {}
    calls: list[tuple[str, int, int]] = []
    real_compute = runs.compute

    def spy(settings=None, progress=None):
        kept["data"] = real_compute(settings, progress)
        return kept["data"]

    def record(self, label, done, total):
        calls.append((label.strip(), done, total))

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(runs, "compute", spy)
        mp.setattr(Progress, "update", record)
        rc = main(["report", "--out", str(out), "--duration", "1.5", "--seed", "1",
                   "--open-loop-duration", "1", "--study-users", "1", "--study-time-limit", "3",
                   "--quiet"])
    return {"rc": rc, "out": out, "parent": parent, "data": kept["data"], "calls": calls,
            "md": (out / "report.md").read_text(encoding="utf-8")}


def _png_size(path: Path) -> tuple[int, int]:
    """(width, height) from a PNG's IHDR chunk, which must come first."""
    head = path.read_bytes()[:24]
    assert head[:8] == PNG_SIGNATURE, f"{path.name} is not a PNG"
    assert head[12:16] == b"IHDR", f"{path.name}: first chunk is not IHDR"
    return struct.unpack(">II", head[16:24])


def test_report_exits_zero_and_links_every_thesis_figure(made):
    assert made["rc"] == 0
    labels = {alt for alt, _ in IMAGE.findall(made["md"])}
    missing = [f for f in THESIS_FIGURES if f not in labels]
    assert not missing, missing


def test_report_md_links_only_existing_files_and_every_image_is_a_png(made):
    out = made["out"]
    images = [target for _, target in IMAGE.findall(made["md"])]
    links = LINK.findall(made["md"])
    assert images and "report.json" in links
    for target in images + links:
        assert (out / target).is_file(), f"report.md links {target}, which does not exist"
    for target in images:
        width, height = _png_size(out / target)
        # Figures are 8-14 in wide at 110 dpi: anything much smaller is a broken draw.
        assert width >= 600 and height >= 300, (target, width, height)


def test_every_png_in_the_folder_is_linked_and_no_temporary_file_is_left(made):
    out = made["out"]
    linked = {target for _, target in IMAGE.findall(made["md"])}
    assert {p.name for p in out.glob("*.png")} == linked
    assert not [p.name for p in out.iterdir() if p.name.startswith(".")]


def test_figures_are_not_blank(made):
    from matplotlib.image import imread

    for path in sorted(made["out"].glob("*.png")):
        img = imread(path)[..., :3]
        # A drawn figure has lines on white: a good share of pixels are not background.
        inked = np.mean(img.min(axis=-1) < 0.9)
        assert inked > 0.01, f"{path.name}: only {inked:.2%} of pixels drawn"


def test_tables_carry_the_thesis_printed_values_as_references(made):
    md = made["md"]
    for printed in ("444.1", "-187.5", "1152.5", "2.22z + 2.22", "1.925z + 1.661",
                    "z^2 - 1.641z + 0.6415", "(2.2313, 3.2775)",
                    "unbounded, unstable (Fig. 3.10)",
                    "converges to the equilibrium (Fig. 3.11)", "~60 %", "~20 %"):
        assert printed in md, printed


def test_reduction_rows_show_our_computed_reductions_beside_the_thesis(made):
    data = json.loads((made["out"] / "report.json").read_text())
    cases = data["cases"]["cases"]
    for after, before, thesis in (("3", "2", "~60 %"), ("4", "3", "~20 %")):
        ours = 1 - np.mean(cases[after]["relative_tracking_error"]) / np.mean(
            cases[before]["relative_tracking_error"])
        row = f"| case {after} vs case {before} | {thesis} | {100 * ours:.1f} % |"
        assert row in made["md"], row


def test_case_table_has_a_row_per_case_including_the_non_adaptive_comparison(made):
    data = json.loads((made["out"] / "report.json").read_text())
    for key, c in data["cases"]["cases"].items():
        rel = c["relative_tracking_error"]
        cells = " | ".join(f"{100 * r:.3g}" for r in rel)
        assert f"| {key} | {c['title']} | {cells} |" in made["md"], key
    assert "3ff" in data["cases"]["cases"]


def test_runs_use_the_requested_duration_seed_and_open_loop_length(made):
    d = made["data"]
    for o in d.outcomes.values():
        assert o.result.config.seeds == (1,)
        assert o.result.trace.steps_done == 1500
    for res in d.open_loop.values():
        assert res.t[-1] == pytest.approx(1.0)
    for rp in d.replays.values():
        assert rp.time.shape == (1500,)


def test_every_stage_reports_progress_to_completion(made):
    finished = {label for label, done, total in made["calls"] if done == total}
    for stage in ("open loop", "case 1", "case 2", "case 3", "case 4", "case 3ff", "models",
                  "study", "figures"):
        assert stage in finished, (stage, finished)


def test_report_md_is_not_replaced_when_a_figure_fails(made, tmp_path, monkeypatch):
    (tmp_path / "report.md").write_text("previous report\n")

    def broken(*args, **kwargs):
        raise RuntimeError("drawing failed")

    # Figure 4.18 comes after the three open-loop figures (an early one keeps this quick).
    monkeypatch.setattr(report, "figure_rls", broken)
    with pytest.raises(RuntimeError, match="drawing failed"):
        report.write_report(tmp_path, made["data"])
    assert (tmp_path / "report.md").read_text() == "previous report\n"
    assert (tmp_path / "fig3_10.png").is_file()  # the figures before it were written
    assert not (tmp_path / "fig4_18.png").exists()
    assert not (tmp_path / "report.json").exists()


def test_out_that_is_a_file_exits_2_before_running(tmp_path, capsys):
    target = tmp_path / "taken"
    target.write_text("")
    assert main(["report", "--out", str(target), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is a file" in err[0]


@pytest.mark.parametrize(
    ("peak", "unit"),
    [(3.0, "rad"), (0.5, "rad"), (0.4, "mrad"), (0.6e-3, "mrad"), (0.4e-3, "\u00b5rad"),
     (2e-5, "\u00b5rad"), (0.0, "\u00b5rad")],
)
def test_angle_unit_keeps_the_largest_value_between_half_and_500_units(peak, unit):
    scale, name = figures.angle_unit([0.0, -peak, np.nan])
    assert name == unit
    if peak > 0:
        assert 0.5 <= scale * peak < 500.0


# ------------------------------------------------- figures that show what they claim


def test_reference_is_drawn_dashed_on_top_of_the_slave_it_coincides_with(made):
    data = made["data"]
    tr = data.outcomes["3"].result.trace
    ref, sl = figures.first_sim(tr.theta_ref), figures.first_sim(tr.theta_slave)
    with figures.styled():
        fig = figures.figure_joints(tr.time, sl, "t", reference=ref, reference_label="ref",
                                    label="slave")
        model = figures.figure_model_joint(data.replays["linear"], 0, "t")
    for ax in [*fig.axes[:3], model.axes[1]]:
        slave, reference = ax.get_lines()[:2]
        assert reference.get_zorder() > slave.get_zorder()
        assert reference.get_linestyle() != "-"
        # The slave shows round the dashes: wider than the reference line.
        assert slave.get_linewidth() > 2 * reference.get_linewidth()


def test_rls_figure_gives_every_series_its_own_colour(made):
    nl = made["data"].replays["nonlinear"]
    with figures.styled():
        fig = figures.figure_rls(nl.time, figures.first_sim(nl.rls_coefficients), "t")
    axes = np.array(fig.axes).reshape(3, 3)
    b_colours = {line.get_color() for ax in axes[:, 2] for line in ax.get_lines()}
    assert b_colours == set(figures.COEFFICIENT_COLORS.values())
    a_colours = {line.get_color() for ax in axes[:, :2].ravel() for line in ax.get_lines()}
    assert not b_colours & a_colours  # b1/b2 share no colour with any filter's a1/a2


def test_reference_moves_only_when_a_master_encoder_count_changes(made):
    # The claim of the error figures' captions: theta_ref is the slave's IK of the master's
    # sensed tip, so its texture is the master's counts.
    tr = made["data"].outcomes["3"].result.trace
    ref = figures.first_sim(tr.theta_ref)
    counts = figures.first_sim(tr.theta_master_sensed)
    ref_moved = (np.diff(ref, axis=0) != 0).any(axis=1)
    count_moved = (np.diff(counts, axis=0) != 0).any(axis=1)
    np.testing.assert_array_equal(ref_moved, count_moved)
    x = report.error_texture(made["data"].outcomes["3"].result)
    assert x.ref_change_fraction == pytest.approx(count_moved.mean())


def test_error_texture_high_band_matches_an_independent_filter(made):
    result = made["data"].outcomes["4"].result
    tr = result.trace
    e = figures.first_sim(tr.theta_ref) - figures.first_sim(tr.theta_slave)
    # The reference: an FFT brick wall at the split, on e less the line through its ends
    # (so the periodic extension has no step to leak into the band).
    n = len(e)
    e = e - e[0] - np.outer(np.arange(n) / (n - 1), e[-1] - e[0])
    f = np.fft.rfftfreq(n, 1e-3)
    spec = np.fft.rfft(e, axis=0) * (f >= report.TEXTURE_SPLIT_HZ)[:, None]
    rms = np.sqrt((np.fft.irfft(spec, n=n, axis=0) ** 2).mean(axis=0))
    # Brick wall vs an 8th-order Butterworth: their band edges differ; the texture is
    # broadband, far above 20 Hz, so by a few per cent of its energy.
    np.testing.assert_allclose(report.error_texture(result).high_rms, rms, rtol=0.15)


def test_error_figures_of_cases_3_and_4_say_what_their_texture_is(made):
    md = made["md"]
    for label in ("Figure 5.10", "Figure 5.13"):
        caption = next(line for line in md.splitlines() if line.startswith(f"*{label}.*"))
        assert "encoder count changes" in caption and "sawtooth" in caption, label


def test_tip_error_figure_has_one_line_per_case_with_the_metrics_rms(made):
    data = made["data"]
    outcomes = [data.outcomes[k] for k in runs.CASE_KEYS]
    with figures.styled():
        fig = figures.figure_tip_errors(outcomes, "t")
    lines = fig.axes[0].get_lines()
    assert len(lines) == len(outcomes)
    for o, line in zip(outcomes, lines, strict=True):
        rms = data.cases["cases"][o.key]["rms_tip_error_mm"]
        assert f"RMS {rms:.3g} mm" in line.get_label()
        assert len({line.get_color() for line in lines}) == len(lines)


def test_the_study_section_has_figure_5_15_and_its_table_thesis_beside_ours(made):
    md = made["md"]
    head = "## Section 5.4 — the user study with simulated trainees (Figure 5.15)"
    assert head in md
    section = md.split(head, 1)[1].split("\n## ", 1)[0]
    assert "![Figure 5.15](fig5_15.png)" in section
    assert (made["out"] / "fig5_15.png").is_file()
    # The population it ran is stated, and is the one asked for.
    st = made["data"].study
    assert st["users_per_group"] == 1 and st["time_limit_s"] == 3.0
    assert "with 1 user per group" in section and "censored at 3 s" in section
    # A row per group and condition with our numbers, the thesis's 19 % / 25 % on the tube.
    rows = [ln for ln in section.splitlines() if ln.startswith("| ") and "condition" not in ln]
    summary = st["summary"]
    assert len(rows) == sum(len(v) for v in summary.values()) == 6
    for group, by_cond in summary.items():
        for cond, s in by_cond.items():
            row = next(r for r in rows if r.startswith(f"| {group} | {cond} |"))
            assert f"{s['time_mean']:.1f} ± {s['time_std']:.1f}" in row
            assert ("19 % / 25 %" in row) == (cond == "tube")
            if cond != "spheres":  # ours in words: a negative reduction is a longer time
                red = st["reductions_percent"][group][cond]
                cell = row.split(" | ")[8]
                assert cell == ("the same" if abs(red) < 0.5 else
                                f"{abs(red):.0f} % {'shorter' if red > 0 else 'longer'}")
    assert json.loads((made["out"] / "report.json").read_text())["study"]["summary"] == summary


def test_without_the_study_the_report_has_no_study_section(made):
    data = dataclasses.replace(made["data"], study=None)
    specs = report.figure_specs(data)
    md = report.render_markdown(data, specs)
    assert "Figure 5.15" not in md and not any(sp.section == "study" for sp in specs)
    assert report_tables.study_rows(data) == []


def test_every_figure_is_a_png_of_200_dpi_and_a_pdf(made):
    pngs = sorted(made["out"].glob("*.png"))
    assert pngs
    for png in pngs:
        data = png.read_bytes()
        i = data.find(b"pHYs")  # pixels per metre, x and y, then the unit (1: metre)
        assert i > 0, f"{png.name} states no resolution"
        ppm_x, ppm_y, unit = struct.unpack(">IIB", data[i + 4:i + 13])
        assert unit == 1 and min(ppm_x, ppm_y) * 0.0254 >= 199.5, png.name
        pdf = png.with_suffix(".pdf")
        assert pdf.read_bytes()[:5] == b"%PDF-", f"{png.name} has no PDF beside it"
        assert f"]({pdf.name})" in made["md"]


def _tick_label_boxes(fig) -> list[tuple[str, object]]:
    """The drawn window boxes of every visible, non-empty tick label in the figure's view."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    if not isinstance(fig.canvas, FigureCanvasAgg):
        FigureCanvasAgg(fig)
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    boxes = []
    for ax in fig.axes:
        for axis, lim, k in ((ax.xaxis, ax.get_xlim(), 0), (ax.yaxis, ax.get_ylim(), 1)):
            lo, hi = min(lim), max(lim)
            span = hi - lo
            for label in axis.get_ticklabels():
                where = label.get_position()[k]
                inside = lo - 1e-9 * span <= where <= hi + 1e-9 * span
                if label.get_visible() and label.get_text().strip() and inside:
                    boxes.append((label.get_text(), label.get_window_extent(renderer)))
    return boxes


def test_no_figure_has_tick_labels_whose_boxes_intersect(made):
    with figures.styled():
        for spec in report.figure_specs(made["data"]):
            boxes = _tick_label_boxes(spec.draw())
            for i, (text_a, a) in enumerate(boxes):
                for text_b, b in boxes[i + 1:]:
                    # Touching edges are not an overlap; half a pixel of shared area is.
                    overlap = (min(a.x1, b.x1) - max(a.x0, b.x0) > 0.5
                               and min(a.y1, b.y1) - max(a.y0, b.y0) > 0.5)
                    assert not overlap, f"{spec.filename}: {text_a!r} overlaps {text_b!r}"


def _flat_panels(fig) -> list[int]:
    """Indices of the panels of ``fig`` that show nothing: lines drawn, every one of them
    constant (a flat line at one value), and no text in the panel saying why."""
    out = []
    for k, ax in enumerate(fig.axes):
        lines = [np.asarray(ln.get_ydata(), dtype=float) for ln in ax.get_lines()]
        lines = [y[np.isfinite(y)] for y in lines if y.size > 2]
        if lines and all(np.ptp(y) == 0 for y in lines if y.size) and not ax.texts:
            out.append(k)
    return out


def test_no_figure_shows_only_flat_lines_without_saying_why(made):
    """Every panel of every report figure either shows something move or says in the panel
    why it is flat (the RLS coefficients blocked by their dead zone), and its caption says
    it too."""
    with figures.styled():
        for spec in report.figure_specs(made["data"]):
            fig = spec.draw()
            assert _flat_panels(fig) == [], f"{spec.filename}: flat panels without a word"
            said = [ax for ax in fig.axes if any("no change" in t.get_text() for t in ax.texts)]
            if said:
                assert "flat" in spec.caption or "no coefficient" in spec.caption, spec.filename


def test_the_flat_panel_check_finds_a_flat_panel():
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure()
    FigureCanvasAgg(fig)
    flat, moving = fig.subplots(1, 2)
    flat.plot(np.arange(10), np.zeros(10))
    moving.plot(np.arange(10), np.arange(10))
    assert _flat_panels(fig) == [0]
    flat.text(0.5, 0.5, "no change from the prior")
    assert _flat_panels(fig) == []


def test_the_tick_label_check_finds_an_overlap():
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(1.0, 1.0))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    ax.set_xticks(np.linspace(0, 1, 30))  # 30 labels in one inch
    boxes = [b for _, b in _tick_label_boxes(fig)]
    assert any(a.overlaps(b) for i, a in enumerate(boxes) for b in boxes[i + 1:])


def test_a_report_replaces_the_previous_one_whole(made):
    # The module's report was written over a previous one (see ``made``): drawing every
    # figure a second time here would show nothing more.
    out = made["out"]
    assert made["rc"] == 0
    assert not (out / "fig_stale.png").exists()  # no figure of the previous report remains
    assert made["md"] != "old report\n" and made["md"].startswith("#")
    assert sorted(p.name for p in made["parent"].iterdir()) == ["rep"]  # no temporary folder


def test_an_interrupted_report_leaves_the_previous_one_untouched(made, tmp_path, monkeypatch,
                                                                capsys):
    out = tmp_path / "rep"
    out.mkdir()
    (out / "report.md").write_text("old report\n")
    (out / "fig5_2.png").write_bytes(b"old figure")
    calls = []

    def interrupted(*args, **kwargs):
        calls.append(args)
        raise KeyboardInterrupt

    monkeypatch.setattr(runs, "compute", lambda settings=None, progress=None: made["data"])
    monkeypatch.setattr(report, "figure_rls", interrupted)  # after the first figures
    assert main(["report", "--out", str(out), "--quiet"]) == 130
    assert calls  # the interruption came while drawing
    assert sorted(p.name for p in out.iterdir()) == ["fig5_2.png", "report.md"]
    assert (out / "fig5_2.png").read_bytes() == b"old figure"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rep"]
    assert "interrupted" in capsys.readouterr().err


def test_a_folder_with_other_files_is_not_replaced(tmp_path, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("keep me")
    assert main(["report", "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "notes.txt is not a report's file" in err
    assert (out / "notes.txt").read_text() == "keep me"
