import json

import numpy as np
import pytest
from click.testing import CliRunner

from ellipca_cli import __version__
from ellipca_cli.cli import main
from ellipca_cli.io import read_contours_csv

from .conftest import noisy_ring


@pytest.fixture
def runner():
    return CliRunner()


def test_version_and_help(runner):
    r = runner.invoke(main, ["--version"])
    assert r.exit_code == 0 and __version__ in r.output
    r = runner.invoke(main, ["--help"])
    for cmd in ("synth", "contours", "run", "loft"):
        assert cmd in r.output


def test_contours_writes_csv_and_plot(runner, tmp_path):
    pts = noisy_ring(np.random.default_rng(0), r=40, noise=1.0)
    np.savetxt(tmp_path / "s.xyz", np.column_stack([pts, np.full(len(pts), 3.0)]))
    before = (tmp_path / "s.xyz").read_bytes()
    r = runner.invoke(
        main,
        [
            "contours",
            str(tmp_path / "s.xyz"),
            "-o",
            str(tmp_path / "c.csv"),
            "--plot",
            str(tmp_path / "c.png"),
        ],
    )
    assert r.exit_code == 0, r.output
    cs, z = read_contours_csv(tmp_path / "c.csv")
    assert z == 3.0 and len(cs) == 1 and cs[0].closed
    assert (tmp_path / "c.png").stat().st_size > 10_000
    assert (tmp_path / "s.xyz").read_bytes() == before
    r = runner.invoke(main, ["contours", str(tmp_path / "s.xyz"), "-o", str(tmp_path / "c.csv")])
    assert r.exit_code == 2 and "use --force" in r.output


def test_bad_input_exit_2_with_file_and_line(runner, tmp_path):
    (tmp_path / "bad.xyz").write_text("0 0\n1 zz\n")
    r = runner.invoke(main, ["contours", str(tmp_path / "bad.xyz"), "-o", str(tmp_path / "o.csv")])
    assert r.exit_code == 2
    assert f"{tmp_path / 'bad.xyz'}:2: non-numeric field 'zz'" in r.output
    assert "Traceback" not in r.output
    assert not (tmp_path / "o.csv").exists()


def test_loft_command(runner, tmp_path):
    r = runner.invoke(main, ["loft", "sample_data/pelvis/truth", "-o", str(tmp_path / "m.ply")])
    assert r.exit_code == 0, r.output
    assert "watertight=True" in r.output and "euler=-2" in r.output
    assert (tmp_path / "m.ply").exists()


def test_synth_command(runner, tmp_path):
    r = runner.invoke(
        main,
        [
            "synth",
            "skull",
            "-o",
            str(tmp_path / "sk"),
            "--slices",
            "3",
            "--noise",
            "2",
            "--no-mesh",
        ],
    )
    assert r.exit_code == 0, r.output
    man = json.loads((tmp_path / "sk" / "manifest.json").read_text())
    assert man["slices"] == 3 and man["noise"] == 2.0
    r = runner.invoke(main, ["synth", "skull", "-o", str(tmp_path / "sk")])
    assert r.exit_code == 2 and "use --force" in r.output
    r = runner.invoke(main, ["synth", "heart", "-o", str(tmp_path / "h")])
    assert r.exit_code == 2


def test_interrupt_exits_130_and_leaves_nothing(runner, tmp_path, monkeypatch):
    import ellipca_cli.pipeline as pl

    def boom(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(pl, "reconstruct_stack", boom)
    out = tmp_path / "o"
    r = runner.invoke(main, ["run", "sample_data/pelvis", "-o", str(out), "-q"])
    assert r.exit_code == 130 and "interrupted" in r.output
    assert not out.exists()
    assert [p.name for p in tmp_path.iterdir()] == []
