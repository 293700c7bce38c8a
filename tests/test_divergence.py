import csv

import pytest
from usage_errors import assert_usage_error

from rl.train_metrics import METRIC_FIELDS
from studies.divergence import main, summarise


def _write(path, losses, aois, evals=None):
    evals = evals or {}
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=METRIC_FIELDS)
        w.writeheader()
        for i, (loss, aoi) in enumerate(zip(losses, aois, strict=True)):
            e = 64 * (i + 1)
            row = dict.fromkeys(METRIC_FIELDS, "")
            row.update(episodes=e, loss=loss, train_average_aoi=aoi)
            if e in evals:
                row["eval_average_aoi"] = evals[e]
                row["eval_objective"] = evals[e] + 0.5  # a cell's curve keeps rows with one
            w.writerow(row)


def _assert_usage_error(argv, needle, capsys):
    assert_usage_error(main, argv, "studies.divergence", needle, capsys)


def test_the_onset_is_the_first_row_past_the_loss_minimum_above_three_times_it(tmp_path):
    losses = [0.02, 0.01, 0.005, 0.004, 0.003, 0.0035, 0.005, 0.0095, 0.05, 1.0]
    aois = [5.0, 4.8, 4.5, 4.3, 4.1, 4.0, 4.1, 4.6, 6.0, 7.0]
    _write(tmp_path / "metrics.csv", losses, aois, evals={320: 4.2, 640: 9.5})
    s = summarise(tmp_path)
    assert (s.min_loss, s.min_loss_at, s.onset_at) == (0.003, 320, 512)
    assert (s.min_train_aoi, s.min_train_aoi_at, s.episodes) == (4.0, 384, 640)
    assert s.last_train_aoi == pytest.approx(sum(aois) / len(aois))
    assert s.evaluations == ((320, 4.2), (640, 9.5))
    assert "onset (> 3x lowest) 512" in s.line()


def test_a_stable_run_has_no_onset_and_bad_input_exits_2(tmp_path, capsys):
    _write(tmp_path / "run.csv", [0.01, 0.005, 0.004, 0.0041, 0.0039], [5, 4.5, 4.2, 4.1, 4.0])
    assert summarise(tmp_path / "run.csv").onset_at is None
    assert main([str(tmp_path / "run.csv")]) == 0
    assert "onset (> 3x lowest) none" in capsys.readouterr().out
    assert main([str(tmp_path / "missing.csv")]) == 2
    _assert_usage_error([], "RUN_DIR", capsys)


def test_a_cell_record_curve_keeps_the_loss_and_gives_the_same_summary(tmp_path):
    import json

    from rl.train_metrics import read_metrics
    from studies.tasks import _curve

    losses = [0.02, 0.01, 0.005, 0.004, 0.003, 0.0035, 0.005, 0.0095, 0.05, 1.0]
    aois = [5.0, 4.8, 4.5, 4.3, 4.1, 4.0, 4.1, 4.6, 6.0, 7.0]
    _write(tmp_path / "metrics.csv", losses, aois, evals={320: 4.2, 640: 9.5})
    curve = _curve(read_metrics(tmp_path / "metrics.csv"))
    assert curve["loss"] == losses
    (tmp_path / "cell.json").write_text(json.dumps({"result": {"curve": curve}}))
    from_csv, from_record = summarise(tmp_path), summarise(tmp_path / "cell.json")
    assert from_record.onset_at == from_csv.onset_at == 512
    assert from_record.evaluations == from_csv.evaluations == ((320, 4.2), (640, 9.5))
    assert from_record.last_train_aoi == pytest.approx(from_csv.last_train_aoi)
    del curve["loss"]
    (tmp_path / "old.json").write_text(json.dumps({"result": {"curve": curve}}))
    assert main([str(tmp_path / "old.json")]) == 2


def test_from_gives_the_worst_aoi_and_best_p1_of_the_late_evaluations(tmp_path, capsys):
    import json

    from rl.train_metrics import read_metrics
    from studies.tasks import _curve

    losses = [0.02, 0.01, 0.005, 0.004, 0.003, 0.0035, 0.005, 0.0095, 0.05, 1.0]
    aois = [5.0, 4.8, 4.5, 4.3, 4.1, 4.0, 4.1, 4.6, 6.0, 7.0]
    # P1 is AoI + 0.5 (_write): the early 9.9 and the late 3.0 are left out or kept by --from.
    _write(tmp_path / "metrics.csv", losses, aois, evals={128: 9.9, 320: 4.2, 448: 3.0, 640: 9.5})
    s = summarise(tmp_path)
    assert s.evaluation_p1 == ((128, 10.4), (320, 4.7), (448, 3.5), (640, 10.0))
    assert s.extremes_from(300) == ((640, 9.5), (448, 3.5))
    assert s.extremes_from(0) == ((128, 9.9), (448, 3.5))
    assert s.extremes_from(641) is None
    curve = _curve(read_metrics(tmp_path / "metrics.csv"))
    (tmp_path / "cell.json").write_text(json.dumps({"result": {"curve": curve}}))
    assert summarise(tmp_path / "cell.json").extremes_from(300) == s.extremes_from(300)
    assert main(["--from", "300", str(tmp_path / "cell.json")]) == 0
    out = capsys.readouterr().out
    assert out.strip().endswith(
        "from 300: worst greedy AoI 9.500 at 640, best greedy P1 3.500 at 448"
    )
    _assert_usage_error(["--from", "-5", str(tmp_path)], "--from", capsys)
    _assert_usage_error(["--from"], "--from", capsys)
    _assert_usage_error(["--from", "abc", str(tmp_path)], "--from", capsys)
