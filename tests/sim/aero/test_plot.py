"""``python -m sim aero plot`` draws the thesis-style figures."""

import matplotlib  # noqa: F401 - the test install has the plot extra; no silent skip

from sim.cli import main


def test_plot_static_surface_and_vlm_curve(tmp_path):
    assert main(["aero", "plot", "CM", "--out", str(tmp_path / "cm.png")]) == 0
    assert (tmp_path / "cm.png").stat().st_size > 10_000
    assert main(["aero", "plot", "rudder-Cn", "--out", str(tmp_path / "r.png")]) == 0
    assert (tmp_path / "r.png").stat().st_size > 5_000


def test_unknown_table_is_an_error(tmp_path):
    assert main(["aero", "plot", "XYZ", "--out", str(tmp_path / "x.png")]) == 2
