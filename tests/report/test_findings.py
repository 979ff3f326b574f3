"""The paper's findings checked on report tables: each rule holds, fails or is not checked as its cells say."""

from dofnerf.report.findings import MAX_AIF_CHANGE_DB, table_findings
from dofnerf.report.tables import Table, TableRow


def _row(scene, row, psnr, backbone="nerf", status="finished"):
    return TableRow(scene=scene, paper_scene=None, row=row, backbone=backbone, label=row,
                    ours={"psnr": psnr, "ssim": None, "lpips": None}, paper={}, status=status)


def _table(number, rows):
    return Table(table=number, suite="bench", rows=rows, show_diff=False, problems=[], notes=[], launch_command=None)


def test_gain_finding_needs_every_scene_and_the_mean():
    t = _table(3, [_row("a", "baseline", 20.0), _row("a", "both", 22.0), _row("b", "baseline", 20.0), _row("b", "both", 21.0)])
    (f,) = table_findings(t, [t])
    assert f.holds is True and "mean +1.50 dB" in f.detail
    # a mean above 1 dB with one scene losing does not hold
    t = _table(2, [_row("a", "baseline", 20.0), _row("a", "both", 23.0), _row("b", "baseline", 20.0), _row("b", "both", 19.9)])
    assert table_findings(t, [t])[0].holds is False
    # every scene gaining, but by less than 1 dB on average, does not hold either
    t = _table(3, [_row("a", "baseline", 20.0), _row("a", "both", 20.5)])
    assert table_findings(t, [t])[0].holds is False


def test_missing_cells_are_not_checked_never_holding():
    t = _table(3, [_row("a", "baseline", 20.0), _row("a", "both", None, status="missing")])
    (f,) = table_findings(t, [t])
    assert f.holds is None and "a" in f.detail and "not checked" in f.line()


def test_table4_takes_nerf_from_another_table():
    t3 = _table(3, [_row("a", "baseline", 20.0), _row("a", "both", 22.0)])
    t4 = _table(4, [_row("a", "baseline", 19.8, "dsnerf"), _row("a", "both", 21.0, "dsnerf")])
    deficit, gain = table_findings(t4, [t3, t4])
    assert deficit.holds is True and "-0.20 dB" in deficit.detail
    assert gain.holds is True
    t4 = _table(4, [_row("a", "baseline", 19.5, "dsnerf"), _row("a", "both", 20.0, "dsnerf")])
    deficit, gain = table_findings(t4, [t3, t4])
    assert deficit.holds is False and gain.holds is False
    assert table_findings(t4, [t4])[0].holds is None  # no NeRF cell anywhere


def test_table5_bound_and_table6_order():
    t5 = _table(5, [_row("a", "baseline", 25.0), _row("a", "both", 25.0 + MAX_AIF_CHANGE_DB - 0.01)])
    assert table_findings(t5, [t5])[0].holds is True
    t5 = _table(5, [_row("a", "baseline", 25.0), _row("a", "both", 25.0 - MAX_AIF_CHANGE_DB - 0.01)])
    assert table_findings(t5, [t5])[0].holds is False
    rows = [_row("a", "baseline", 20.0), _row("a", "aperture_only", 20.5), _row("a", "focus_only", 20.2), _row("a", "both", 21.0)]
    t6 = _table(6, rows)
    assert table_findings(t6, [t6])[0].holds is True
    rows[2] = _row("a", "focus_only", 19.9)  # a single row below NeRF
    t6 = _table(6, rows)
    assert table_findings(t6, [t6])[0].holds is False


def test_each_table_is_checked_on_its_own_backbone():
    # the built-in tables: grid cells in Tables 3 and 6, the depth loss on the grid in Table 4
    t3 = _table(3, [_row("a", "baseline", 20.0, "grid"), _row("a", "both", 21.5, "grid")])
    (f,) = table_findings(t3, [t3])
    assert f.holds is True and "+1.50 dB" in f.detail
    t4 = _table(4, [_row("a", "baseline", 20.1, "dsgrid"), _row("a", "both", 21.2, "dsgrid")])
    deficit, gain = table_findings(t4, [t3, t4])
    assert deficit.holds is True and "+0.10 dB" in deficit.detail and gain.holds is True
    # NeRF cells of two backbones for the scene: which one DS-NeRF is compared with is ambiguous
    t2 = _table(2, [_row("a", "baseline", 25.0, "nerf")])
    assert table_findings(t4, [t2, t3, t4])[0].holds is None
    rows = [_row("a", "baseline", 20.0, "grid"), _row("a", "aperture_only", 20.5, "grid"),
            _row("a", "focus_only", 19.5, "grid"), _row("a", "both", 21.0, "grid")]
    t6 = _table(6, rows)
    (f6,) = table_findings(t6, [t6])
    assert f6.holds is False and "focus 19.50" in f6.detail
