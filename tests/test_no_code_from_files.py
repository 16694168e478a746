"""No code from a user's file runs: every entry point that reads a pickle (ACTOR's .pkl) or a
torch file (checkpoints, best weights, --init-from, the HumanAct12 classifier) is handed a
file whose unpickling would create a marker file. Each must refuse it with a one-line error
(exit code 2, no traceback) and the marker must not exist."""
import os
import pickle

import numpy as np
import pytest

from posegen.cli import main

torch = pytest.importorskip("torch")


class Payload:
    """Unpickling this calls open(marker, "w"): the file appears if any code from the pickle runs."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


def write_pickle(path, marker):
    payload = {"joints3D": [np.zeros((10, 24, 3))], "y": [Payload(marker)]}
    path.write_bytes(pickle.dumps(payload))
    return str(path)


def write_torch(path, marker):
    torch.save({"model": {"w": torch.zeros(2)}, "iteration": Payload(marker)}, str(path))
    return str(path)


def run(argv, capsys):
    code = main([str(a) for a in argv])
    err = capsys.readouterr().err
    return code, err


def assert_refused(code, err, marker, *words):
    assert code == 2, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert all(w in err for w in words), err
    assert not os.path.exists(marker), "code from the file ran"


@pytest.mark.parametrize("command", [["preview", "{pkl}", "--out", "{tmp}/strip.png"],
                                     ["data", "stats", "{pkl}"],
                                     ["eval", "--protocol", "humanact12", "--data", "{pkl}", "--report", "{tmp}/r"]])
def test_pickles_given_on_the_command_line_run_no_code(command, tmp_path, capsys):
    marker = tmp_path / "ran"
    pkl = write_pickle(tmp_path / "evil.pkl", marker)
    argv = [a.format(pkl=pkl, tmp=tmp_path) for a in command]
    assert_refused(*run(argv, capsys), marker, "evil.pkl", "io.open")


def test_the_restricted_unpickler_still_reads_arrays(tmp_path):
    from posegen.train import datasets

    data = {"joints3D": [np.zeros((12, 24, 3), np.float32)], "y": [np.int64(1)]}
    (tmp_path / "ok.pkl").write_bytes(pickle.dumps(data))
    (clip,) = datasets.iter_humanact12_pkl(tmp_path / "ok.pkl")
    assert clip.action == "walk" and clip.num_frames == 12


def test_torch_files_run_no_code(tmp_path, capsys, sample_dir, monkeypatch):
    monkeypatch.setenv("POSEGEN_CACHE", str(tmp_path / "cache"))
    marker = tmp_path / "ran"
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    write_torch(run_dir / "checkpoint.pt", marker)
    assert_refused(*run(["export", run_dir], capsys), marker, "checkpoint.pt", "not a PoseGen checkpoint")
    evil = write_torch(tmp_path / "evil.pt", marker)
    train = ["train", "--data", sample_dir, "--variant", "a2m", "--iterations", "1", "--batch-size", "4", "--no-export"]
    assert_refused(*run([*train, "--out", run_dir], capsys), marker, "checkpoint.pt")  # resume
    assert_refused(*run([*train, "--out", tmp_path / "fresh", "--init-from", evil], capsys), marker, "evil.pt")
    assert not (tmp_path / "fresh" / "checkpoint.pt").exists()
    pkl_ok = tmp_path / "ok.pkl"
    pkl_ok.write_bytes(pickle.dumps({"joints3D": [np.zeros((70, 24, 3))], "y": [1]}))
    code, err = run(["eval", "--protocol", "humanact12", "--data", pkl_ok, "--classifier", evil,
                     "--report", tmp_path / "r"], capsys)
    assert_refused(code, err, marker, "evil.pt", "not an Action2Motion classifier checkpoint")


def test_best_weights_file_runs_no_code(tmp_path, capsys):
    """A run folder whose checkpoint is genuine but whose best.pt is not."""
    from posegen.train.trainer import TrainConfig

    marker = tmp_path / "ran"
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    torch.save({"model": {}, "optimizer": {}, "iteration": 1, "history": [], "train_config": vars(TrainConfig()).copy(),
                "model_config": {"variant": "a2m"}, "lineage": [], "monitor": []}, str(run_dir / "checkpoint.pt"))
    write_torch(run_dir / "best.pt", marker)
    assert_refused(*run(["export", run_dir], capsys), marker, "best.pt")
