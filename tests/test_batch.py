"""`posegen batch`: the same bytes however a job is split or run (in process, on local Ray
workers, on a two-node cluster losing a node), resumed without rewriting a file, bad input
refused in one line before anything is written."""
import json
import os
import signal
import subprocess
import sys
import threading
import time

import pytest

from posegen import batch
from posegen.cli import build_parser, main

JOB = ["--action", "walk,run", "--count", "5", "--frames", "16", "--format", "npz,bvh,glb"]


def _job(out, *extra, workers="0"):
    args = build_parser().parse_args(["batch", *JOB, "--out", str(out), "--workers", workers, "--quiet", *extra])
    return batch.merge_job_file(args, args._parser)


def _make(out, *extra):
    from posegen.cli import _bvh_options, _guide_options

    args = _job(out, *extra)
    return batch.make_job(args, _bvh_options(args), _guide_options(args))


def _files(out):
    """{relative path: bytes} of a job folder's outputs (not its own batch.* files, nor hidden
    ones: the lock, temporaries of killed workers)."""
    found = {}
    for root, _, files in os.walk(out):
        for f in files:
            rel = os.path.relpath(os.path.join(root, f), out)
            if not rel.startswith("batch.") and not any(part.startswith(".") for part in rel.split(os.sep)):
                with open(os.path.join(root, f), "rb") as fh:
                    found[rel] = fh.read()
    return found


def _check_manifest(out, files):
    """Every file recorded exactly once, with its sha256, and nothing else."""
    import hashlib

    with open(os.path.join(out, batch.MANIFEST_NAME), encoding="utf-8") as f:
        names = [json.loads(line)["file"] for line in f if '"file"' in line]
    assert len(names) == len(set(names)), "a file recorded twice"
    recorded = batch.read_manifest(str(out))
    assert set(recorded) == set(files)
    assert all(hashlib.sha256(files[k]).hexdigest() == v for k, v in recorded.items())


def test_seeds_depend_on_the_job_and_index_only():
    s = batch.motion_seed
    assert s(0, "walk", None, 3) == s(0, "walk", None, 3)
    assert len({s(0, "walk", None, i) for i in range(100)} | {s(1, "walk", None, 0), s(0, "run", None, 0)}) == 102
    assert all(0 <= s(7, "walk", "happy", i) < 2 ** 31 for i in range(10))


def test_shards_are_planned_lazily_and_cover_every_motion(tmp_path):
    job = _make(tmp_path / "o", "--shard-size", "2")
    shards = list(job.shards())
    assert job.num_shards == len(shards) == 6 and job.total == 10
    assert [(s.action, s.start, s.stop) for s in shards[:3]] == [("walk", 0, 2), ("walk", 2, 4), ("walk", 4, 5)]
    big = batch.Job(out="x", actions=("walk",), styles=(None,), count=10 ** 9, seed=0, values={}, formats=("npz",),
                    bvh=None, guides=None)
    it = big.shards()
    assert next(it).stop == 16 and big.shard(big.num_shards - 1).stop == 10 ** 9  # nothing held for a billion


def test_bytes_do_not_depend_on_the_shards_and_a_resume_rewrites_nothing(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    batch.run(_make(a, "--shard-size", "2"), batch.InlineExecutor())
    batch.run(_make(b, "--shard-size", "3"), batch.InlineExecutor())
    files = _files(a)
    assert len(files) == 30 and files == _files(b)
    _check_manifest(a, files)
    # A job that died: a shard's record and some of its files gone, a torn manifest line.
    with open(a / batch.MANIFEST_NAME, "rb") as f:
        lines = f.read().splitlines(keepends=True)
    with open(a / batch.MANIFEST_NAME, "wb") as f:
        f.writelines(lines[:-8])  # the last shard (run 4: 3 files and its end line) and shard 4 (run 2, 3) in part
        f.write(b'{"file": "run/run_0')
    os.unlink(a / "run" / "run_000004.npz")
    os.unlink(a / "run" / "run_000002.glb")
    kept = {k: os.stat(a / k).st_mtime_ns for k in files if os.path.exists(a / k)}
    progress = batch.run(_make(a, "--shard-size", "2"), batch.InlineExecutor())
    assert progress.skipped == 7 and progress.done == 10
    assert _files(a) == files
    _check_manifest(a, files)
    assert all(os.stat(a / k).st_mtime_ns == t for k, t in kept.items()), "a finished file was written again"
    assert not [n for _, d, fs in os.walk(a) for n in d + fs if n.endswith(".partial")]


def test_cli_batch_in_process_with_guides_and_directed_options(tmp_path):
    path = tmp_path / "path.json"
    path.write_text("[[0, 0], [2, 0], [2, 2]]")
    job = tmp_path / "job.json"
    job.write_text(json.dumps({"action": ["walk"], "count": 2, "format": ["npz", "openpose"], "guide_size": "64x64",
                               "path": str(path), "root_motion": True, "foot_lock": False}))
    out = tmp_path / "o"
    assert main(["batch", "--job", str(job), "--out", str(out), "--workers", "0", "--quiet"]) == 0
    spec = json.loads((out / batch.JOB_NAME).read_text())
    assert spec["root_motion"] is True and spec["foot_lock"] is False and spec["action"] == "walk"
    files = _files(out)
    assert {"walk/walk_000000.npz", "walk/walk_000001.npz"} <= set(files)
    assert any(k.startswith("walk/walk_000001_openpose/") for k in files)
    _check_manifest(out, files)
    # Another job into the same folder: refused, naming the field.
    assert main(["batch", "--job", str(job), "--count", "3", "--out", str(out), "--workers", "0", "--quiet"]) == 2


@pytest.mark.parametrize("argv, message", [
    (["--action", "walk,fly"], "unknown action 'fly'; valid: "),
    (["--format", "npz,obj"], "unknown format(s) obj; valid: npz"),
    (["--style", "angry-ish"], "unknown style 'angry-ish'"),
    (["--path", "missing.json"], "path file missing.json: no such file"),
    (["--count", "0"], "--count (motions per action and style) must be at least 1"),
    (["--job", "JOB", "field"], "job file"),
])
def test_bad_input_is_one_line_exit_2_and_nothing_written(tmp_path, capsys, argv, message):
    if argv[0] == "--job":
        (tmp_path / "job.json").write_text(json.dumps({"guide_camera": "spin"}))
        argv, message = ["--job", str(tmp_path / "job.json")], "field 'guide_camera': 'spin' is not one of fixed, follow, orbit"
    out = tmp_path / "o"
    assert main(["batch", *argv, "--out", str(out), "--workers", "0"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err, err
    assert not out.exists()


def test_job_file_fields_are_checked_against_the_flags(tmp_path):
    job = tmp_path / "job.json"
    for data, message in (({"cout": 3}, "unknown field 'cout'; valid: action, count"),
                          ({"frames": "ten"}, "field 'frames' must be a whole number"),
                          ({"loop": "yes"}, "field 'loop' must be true or false"),
                          ([1, 2], "must hold a JSON object")):
        job.write_text(json.dumps(data))
        with pytest.raises(batch.BatchError, match=message.replace("(", r"\(")):
            _job(tmp_path / "o", "--job", str(job))
    job.write_text(json.dumps({"count": 9, "frames": 30}))
    args = _job(tmp_path / "o", "--job", str(job), "--frames", "40")
    assert args.frames == 40 and args.count == 5  # flags win (the JOB flags give --count 5)


def test_without_ray_one_line_says_how_to_install_it(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)
    assert main(["batch", *JOB, "--out", str(tmp_path / "o"), "--workers", "2"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"posegen batch: error: {batch.INSTALL_HINT}"
    assert not (tmp_path / "o").exists()


def _needs_ray():
    return pytest.importorskip("ray")


@pytest.mark.slow
def test_two_local_ray_workers_write_the_bytes_of_an_in_process_run(tmp_path):
    _needs_ray()
    ref, out = tmp_path / "ref", tmp_path / "ray"
    batch.run(_make(ref), batch.InlineExecutor())
    executor = batch.RayExecutor(workers=2)
    try:
        batch.run(_make(out, "--shard-size", "3"), executor)
    finally:
        executor.close()
    files = _files(ref)
    assert _files(out) == files
    _check_manifest(out, files)


@pytest.mark.slow
def test_a_killed_job_run_again_does_only_what_is_missing(tmp_path):
    _needs_ray()
    ref, out = tmp_path / "ref", tmp_path / "job"
    extra = ["--count", "12", "--shard-size", "2"]
    batch.run(_make(ref, *extra), batch.InlineExecutor())
    argv = [sys.executable, "-m", "posegen.cli", "batch", *JOB, *extra, "--out", str(out), "--workers", "2", "--quiet"]
    proc = subprocess.Popen(argv, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    manifest = out / batch.MANIFEST_NAME
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and (not manifest.exists() or manifest.read_text().count("shard_done") < 3):
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)  # the driver and its local Ray cluster, at once
    proc.wait()
    assert manifest.read_text().count("shard_done") < 12, "the job finished before it was killed"
    kept = {k: os.stat(out / k).st_mtime_ns for k in _files(out)}
    assert subprocess.run(argv, capture_output=True, timeout=300).returncode == 0
    files = _files(ref)
    assert _files(out) == files
    _check_manifest(out, files)
    assert all(os.stat(out / k).st_mtime_ns == t for k, t in kept.items()), "a finished file was written again"
    assert not [n for _, d, fs in os.walk(out) for n in d + fs if n.endswith(".partial")]


@pytest.mark.slow
def test_a_two_node_cluster_losing_a_node_mid_run_writes_every_file_once(tmp_path):
    _needs_ray()
    from ray.cluster_utils import Cluster

    ref, out = tmp_path / "ref", tmp_path / "cluster"
    extra = ["--count", "10", "--shard-size", "1", "--frames", "40"]
    batch.run(_make(ref, *extra), batch.InlineExecutor())
    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 0})
    cluster.add_node(num_cpus=1)
    doomed = cluster.add_node(num_cpus=1)
    manifest = out / batch.MANIFEST_NAME
    killed = threading.Event()

    def kill_when_started():
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            if manifest.exists() and manifest.read_text().count("shard_done") >= 3:
                cluster.remove_node(doomed, allow_graceful=False)
                killed.set()
                return
            time.sleep(0.02)

    watcher = threading.Thread(target=kill_when_started)
    try:
        executor = batch.RayExecutor(address=cluster.address)
        assert executor.workers == 2
        watcher.start()
        try:
            progress = batch.run(_make(out, *extra), executor)
        finally:
            executor.close()
        watcher.join()
    finally:
        cluster.shutdown()
    assert killed.is_set() and progress.done == progress.total == 20
    files = _files(ref)
    assert _files(out) == files
    _check_manifest(out, files)
    assert not [n for _, d, fs in os.walk(out) for n in d + fs if n.endswith(".partial")]
