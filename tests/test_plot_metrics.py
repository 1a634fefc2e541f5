"""scripts/plot_metrics.py: training diagnostics of run folders as one PNG."""

import sys
from pathlib import Path

import imageio.v3 as iio

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
import plot_metrics  # noqa: E402


def write_run(folder: Path, rows: list[dict]) -> Path:
    folder.mkdir(parents=True)
    keys = list(rows[0])
    (folder / "metrics.csv").write_text("\n".join([",".join(keys)] + [",".join(str(r[k]) for k in keys) for r in rows]))
    return folder


def test_plots_each_logged_key_per_run_and_reads_the_csv_exactly(tmp_path):
    a = write_run(tmp_path / "a", [{"step": 50, "low_actor/ess": 1.0, "high_actor/mse": 4.0},
                                   {"step": 100, "low_actor/ess": 0.5, "high_actor/mse": 2.5}])
    b = write_run(tmp_path / "b", [{"step": 50, "low_actor/ess": 0.25, "value/v_min": -3.0}])
    curves = plot_metrics.read_metrics(a)
    assert curves == {"low_actor/ess": [(50, 1.0), (100, 0.5)], "high_actor/mse": [(50, 4.0), (100, 2.5)]}
    assert plot_metrics.read_metrics(a, max_step=75) == {"low_actor/ess": [(50, 1.0)], "high_actor/mse": [(50, 4.0)]}
    out = tmp_path / "fig.png"
    assert plot_metrics.main([str(a), str(b), "--out", str(out), "--labels", "with,without"]) == 0
    image = iio.imread(out)
    assert image.ndim == 3 and image.shape[1] > image.shape[0]  # three panels in one row: the three keys logged


def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys):
    assert plot_metrics.main([str(tmp_path / "missing"), "--out", str(tmp_path / "x.png")]) == 2
    assert "no metrics.csv" in capsys.readouterr().err
    run = write_run(tmp_path / "r", [{"step": 1, "dp/loss": 0.5}])
    assert plot_metrics.main([str(run), "--out", str(tmp_path / "x.png")]) == 2
    assert "none of the runs logged" in capsys.readouterr().err and not (tmp_path / "x.png").exists()
