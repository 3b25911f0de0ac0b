"""`sim --plot`: the one-run figure through the real Typer app."""

from __future__ import annotations

from PIL import Image
from typer.testing import CliRunner

from groundstation.cli import app

runner = CliRunner()


def _sim(*args: str):
    return runner.invoke(app, ["sim", "--duration", "2", "--quiet", *args])


def _image(path) -> tuple[int, int]:
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with Image.open(path) as im:
        im.verify()  # raises on a truncated or corrupt PNG
    with Image.open(path) as im:
        return im.size


def test_sim_plot_writes_a_readable_png(tmp_path) -> None:
    f = tmp_path / "f.png"
    res = _sim("--controller", "eic", "--plot", str(f))
    assert res.exit_code == 0, res.output
    w, h = _image(f)
    # A figure of several panels, not an empty canvas: at least 800 × 700 px, and
    # drawn content takes bytes (a blank 1000 × 900 PNG compresses to a few kB).
    assert w >= 800 and h >= 700
    assert f.stat().st_size > 30_000


def test_the_c_row_is_there_for_eic_and_not_for_mpcmb(tmp_path) -> None:
    eic, mpcmb = tmp_path / "eic.png", tmp_path / "mpcmb.png"
    assert _sim("--controller", "eic", "--plot", str(eic)).exit_code == 0
    assert _sim("--controller", "mpcmb", "--plot", str(mpcmb)).exit_code == 0
    (we, he), (wm, hm) = _image(eic), _image(mpcmb)
    assert we == wm and he > hm  # one more row of panels, same width


def test_sim_plot_3d(tmp_path) -> None:
    f = tmp_path / "d3.png"
    res = _sim("--controller", "ic", "--model", "3d", "--plot", str(f))
    assert res.exit_code == 0, res.output
    w, h = _image(f)
    assert w >= 1000 and h >= 700  # three axis columns


def test_a_missing_directory_exits_2_before_the_run(tmp_path) -> None:
    f = tmp_path / "nowhere" / "f.png"
    mj = tmp_path / "m.json"
    res = _sim("--plot", str(f), "--metrics", str(mj))
    assert res.exit_code == 2
    assert "does not exist" in res.output and "Traceback" not in res.output
    assert not f.exists() and not mj.exists()  # refused before anything ran


def test_a_directory_or_another_suffix_exits_2(tmp_path) -> None:
    assert _sim("--plot", str(tmp_path)).exit_code == 2
    res = _sim("--plot", str(tmp_path / "f.jpg"))
    assert res.exit_code == 2 and ".png" in res.output
