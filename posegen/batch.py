"""`posegen batch`: many motions as one job, spread over a Ray cluster (a local one by default),
in shards that are deterministic, resumable and recorded in a manifest.

    job (flags or a JSON job file) -> shards, enumerated lazily -> each shard on a worker:
      per motion: pipeline.Request.make(...) -> pipeline.generate() -> the writers of
      `posegen generate` (posegen.formats.write_motions) into a hidden temporary folder ->
      each file moved into place (never over a file already there)
    -> the driver appends every file and its sha256 to batch.manifest.jsonl as shards finish.

Motion i of (action, style) gets the seed motion_seed(job seed, action, style, i): its bytes do
not depend on the shard it fell in, the number of workers, or on which attempt wrote it. A job
run again into its folder skips the shards its manifest holds and, within the others, the files
already in place (a file appears only by an atomic rename, so one there is whole).

Ray is imported only here, and only when a job runs on it (workers > 0): without Ray installed
the rest of PoseGen works, and `posegen batch` says how to install it.
"""
from __future__ import annotations

import argparse
import contextlib
import dataclasses
import hashlib
import json
import os
import shutil
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from typing import Any

from posegen_core.errors import PoseGenError

from . import options, pipeline
from .formats import file_to_sha256

JOB_NAME = "batch.job.json"
MANIFEST_NAME = "batch.manifest.jsonl"
PROGRESS_NAME = "batch.progress.json"
LOCK_NAME = ".batch.lock"
TEMP_PREFIX = ".batch-"
INSTALL_HINT = "posegen batch runs on Ray, which is not installed: pip install 'posegen[batch]' (or pip install ray)"
# The options of `generate` a batch takes as they are; action and style take comma-separated
# lists, count is per (action, style).
PER_MOTION = tuple(o for o in options.GENERATE if o.name not in ("action", "style", "count", "seed"))
# Flags that say how a job runs, not what it makes: not part of the job (nor of its seeds).
RUN_FLAGS = ("job", "workers", "address", "quiet")


class BatchError(PoseGenError):
    """A job that cannot run: a bad job file or field, an output folder holding another job."""


def motion_seed(seed: int, action: str, style: str | None, index: int) -> int:
    """The seed of motion `index` of (action, style) in a job of seed `seed`: 31 bits of a
    SHA-256, so the same on every machine and independent of how the job is split."""
    key = f"posegen-batch:{seed}:{action}:{style or ''}:{index}".encode()
    return int.from_bytes(hashlib.sha256(key).digest()[:4], "big") & 0x7FFFFFFF


@dataclasses.dataclass(frozen=True)
class Job:
    """What a batch makes. values: the PER_MOTION options (files already read: path as
    waypoints, poses as Motions, so workers need not see the files); formats: write_motions'
    names; bvh, guides: posegen.formats.BvhOptions and openpose.GuideOptions."""

    out: str
    actions: tuple[str, ...]
    styles: tuple[str | None, ...]
    count: int
    seed: int
    values: dict[str, Any]
    formats: tuple[str, ...]
    bvh: Any
    guides: Any
    body: bool = True
    model: str | None = None
    shard_size: int = 16
    spec: dict[str, Any] = dataclasses.field(default_factory=dict)  # the job as given: batch.job.json

    @property
    def combos(self) -> list[tuple[str, str | None]]:
        return [(a, s) for a in self.actions for s in self.styles]

    @property
    def total(self) -> int:
        return self.count * len(self.actions) * len(self.styles)

    @property
    def shards_per_combo(self) -> int:
        return -(-self.count // self.shard_size)

    @property
    def num_shards(self) -> int:
        return self.shards_per_combo * len(self.actions) * len(self.styles)

    def shard(self, number: int) -> Shard:
        combo, k = divmod(number, self.shards_per_combo)
        action, style = self.combos[combo]
        start = k * self.shard_size
        return Shard(number, action, style, start, min(start + self.shard_size, self.count))

    def shards(self, skip: Callable[[int], bool] = lambda n: False) -> Iterator[Shard]:
        """The shards in order, made one at a time (a job of any size is planned in flat memory)."""
        for number in range(self.num_shards):
            if not skip(number):
                yield self.shard(number)

    def stem(self, action: str, style: str | None, index: int) -> str:
        """The motion's path inside out, without extension: walk_happy/walk_happy_000012."""
        name = action + (f"_{style}" if style else "")
        return f"{name}/{name}_{index:0{max(6, len(str(self.count - 1)))}d}"

    def request(self, action: str, style: str | None, index: int) -> pipeline.Request:
        return pipeline.Request.make(model=self.model, action=action, style=style, count=1,
                                     seed=motion_seed(self.seed, action, style, index), **self.values)


@dataclasses.dataclass(frozen=True)
class Shard:
    number: int
    action: str
    style: str | None
    start: int
    stop: int


# ------------------------------------------------------------------ the job from flags or a file

def job_file_values(path: str, parser: argparse.ArgumentParser) -> dict[str, Any]:
    """{dest: value} of a JSON job file, each field checked against the batch flag of that name
    (its type and choices): BatchError naming the file, the field and what is valid."""
    data = pipeline.json_file_to_data(path, "job file", BatchError)
    if not isinstance(data, dict):
        raise BatchError(f"job file {path}: must hold a JSON object of fields (as the flags: action, count, format, ...)")
    actions = {a.dest: a for a in parser._actions if a.dest not in ("help", *RUN_FLAGS) and a.option_strings}
    out = {}
    for key, value in data.items():
        dest = key.replace("-", "_")
        action = actions.get(dest)
        if action is None:
            raise BatchError(f"job file {path}: unknown field {key!r}; valid: {', '.join(sorted(actions))}")
        out[dest] = _field(path, key, value, action)
    return out


def _field(path: str, key: str, value: Any, action: argparse.Action) -> Any:
    where = f"job file {path}: field {key!r}"
    if action.nargs == 0:  # --flag / --no-flag / store_true
        if not isinstance(value, bool):
            raise BatchError(f"{where} must be true or false, got {value!r}")
        return value
    if value is None:
        return None
    if key in ("action", "style", "format") and isinstance(value, list):  # lists as JSON arrays too
        if not all(isinstance(v, str) for v in value):
            raise BatchError(f"{where} must be a list of names, got {value!r}")
        value = ",".join(value)
    kind: Any = action.type or str
    if kind is int:
        ok = isinstance(value, int) and not isinstance(value, bool)
    elif kind is float:
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
    else:
        ok = isinstance(value, str)
    if not ok:
        raise BatchError(f"{where} must be {'a whole number' if kind is int else 'a number' if kind is float else 'text'}, "
                         f"got {value!r}")
    value = kind(value)
    if action.choices is not None and value not in action.choices:
        raise BatchError(f"{where}: {value!r} is not one of {', '.join(map(str, action.choices))}")
    return value


def merge_job_file(args: argparse.Namespace, parser: argparse.ArgumentParser) -> argparse.Namespace:
    """args with the job file's fields where the command line left a flag at its default."""
    if not args.job:
        return args
    merged = vars(args).copy()
    for dest, value in job_file_values(args.job, parser).items():
        if getattr(args, dest) == parser.get_default(dest):
            merged[dest] = value
    return argparse.Namespace(**merged)


def _names(flag: str, text: str | None) -> list[str | None]:
    if text is None:
        return [None]
    names = [n.strip() for n in text.split(",")]
    if not all(names):
        raise BatchError(f"{flag} must be comma-separated names, got {text!r}")
    return list(dict.fromkeys(names))


def make_job(args: argparse.Namespace, bvh: Any, guides: Any) -> Job:
    """The Job of parsed batch flags (job file merged); everything checked, nothing written.
    bvh, guides: the BvhOptions and GuideOptions the CLI made of the same flags."""
    from posegen.formats import parse_formats

    formats = tuple(parse_formats(args.format))
    actions = [a for a in _names("--action", args.action) if a is not None]
    styles = _names("--style", args.style)
    if not isinstance(args.count, int) or args.count < 1:
        raise BatchError(f"--count (motions per action and style) must be at least 1, got {args.count!r}")
    if not isinstance(args.seed, int) or args.seed < 0:
        raise BatchError(f"--seed must be a whole number of at least 0, got {args.seed!r}")
    if not isinstance(args.shard_size, int) or args.shard_size < 1:
        raise BatchError(f"--shard-size must be at least 1, got {args.shard_size!r}")
    gen = pipeline.generator(args.model)
    for a in actions:
        if a not in gen.actions:
            raise BatchError(f"--action: unknown action {a!r}; valid: {', '.join(gen.actions)}")
    for s in styles:
        if s is not None and s not in gen.styles:
            raise BatchError(f"--style: unknown style {s!r}; valid: {', '.join(gen.styles) or 'none (this model has no styles)'}")
    values = options.values_of(args, PER_MOTION)
    # Files read once here (errors name them), handed to workers as data.
    if isinstance(values.get("path"), str):
        values["path"] = pipeline.read_waypoints(values["path"])
    for name, frame in (("from_pose", -1), ("to_pose", 0)):
        if isinstance(values.get(name), str):
            values[name] = pipeline.read_pose(values[name], frame)
    spec = {k: v for k, v in sorted(vars(args).items())
            if k not in RUN_FLAGS and k not in ("func", "subcommand", "invocation", "out", "_parser")}
    job = Job(out=os.path.abspath(args.out), actions=tuple(actions), styles=tuple(styles), count=args.count,
              seed=args.seed, values=values, formats=formats, bvh=bvh, guides=guides, body=not args.no_body,
              model=args.model, shard_size=args.shard_size, spec=spec)
    pipeline.generate(job.request(actions[0], styles[0], 0))  # the options as the pipeline sees them: errors now
    return job


# ------------------------------------------------------------------ one shard (on a worker)

def _hashes(path: str, rel: str) -> dict[str, str]:
    """{relative path: sha256} of a file, or of every file in a folder (the pose guides)."""
    if not os.path.isdir(path):
        return {rel: file_to_sha256(path)}
    out = {}
    for root, _, files in os.walk(path):
        for f in files:
            full = os.path.join(root, f)
            out[os.path.join(rel, os.path.relpath(full, path))] = file_to_sha256(full)
    return dict(sorted(out.items()))


def _place(src: str, dst: str) -> bool:
    """Move a finished file or folder into place unless something is there already (a
    finished copy: by determinism the same bytes). True if it was placed."""
    try:
        if os.path.isdir(src):
            if os.path.exists(dst):
                return False
            os.rename(src, dst)  # fails if another attempt placed a (non-empty) folder meanwhile
        else:
            os.link(src, dst)  # fails if dst exists: never replaces a file
            os.unlink(src)
        return True
    except FileExistsError:
        return False
    except OSError:
        if os.path.exists(dst):
            return False
        raise


def _suffix(fmt: str) -> str:
    """What write_motions puts after a one-motion set's stem, without its index: .npz, .glb, _openpose."""
    from posegen.formats import output_paths

    return output_paths("", "", [fmt], 1)[0].removeprefix("_000")


def run_shard(job: Job, shard: Shard) -> list[dict[str, str]]:
    """Make and write the shard's missing files; [{"file", "sha256"}] of all its files. BLAS on
    one thread: its sums, and so the last bits of every file, depend on its thread count."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # optional at run time: then the worker's environment says one thread
        return _run_shard(job, shard)
    with threadpool_limits(limits=1):
        return _run_shard(job, shard)


def _run_shard(job: Job, shard: Shard) -> list[dict[str, str]]:
    from posegen.formats import write_motions

    records: list[dict[str, str]] = []
    for index in range(shard.start, shard.stop):
        stem = job.stem(shard.action, shard.style, index)
        final = {fmt: os.path.join(job.out, stem + _suffix(fmt)) for fmt in job.formats}
        missing = [fmt for fmt in job.formats if not os.path.exists(final[fmt])]
        hashes: dict[str, str] = {}
        if missing:
            folder = os.path.dirname(final[missing[0]])
            os.makedirs(folder, exist_ok=True)
            motion = pipeline.generate(job.request(shard.action, shard.style, index))
            tmp = tempfile.mkdtemp(prefix=TEMP_PREFIX, suffix=".partial", dir=folder)
            try:
                written = write_motions(motion, tmp, "m", missing, bvh=job.bvh, body=job.body, guides=job.guides)
                with open(written[-1], encoding="utf-8") as f:
                    made = json.load(f)["files"]
                for fmt, path in zip(missing, written):
                    inner = os.path.relpath(path, tmp)
                    rel = os.path.relpath(final[fmt], job.out)
                    for key, digest in made.items():
                        if key == inner or key.startswith(inner + os.sep):
                            hashes[rel + key[len(inner):]] = digest
                    if not _place(path, final[fmt]):  # placed by an earlier attempt: hash what is there
                        hashes = {k: v for k, v in hashes.items() if not (k == rel or k.startswith(rel + os.sep))}
                        hashes.update(_hashes(final[fmt], rel))
            finally:
                shutil.rmtree(tmp, ignore_errors=True)
        for fmt in job.formats:
            rel = os.path.relpath(final[fmt], job.out)
            if fmt not in missing:
                hashes.update(_hashes(final[fmt], rel))
        records += [{"file": k, "sha256": v} for k, v in sorted(hashes.items())]
    return records


# ------------------------------------------------------------------ executors

class InlineExecutor:
    """Shards one after another in this process: no Ray (the reference run of a job)."""

    def __init__(self) -> None:
        self.workers = 1

    def map(self, job: Job, shards: Iterator[Shard]) -> Iterator[tuple[Shard, list[dict[str, str]]]]:
        for shard in shards:
            yield shard, run_shard(job, shard)

    def close(self) -> None:
        pass


def _ray():
    try:
        import ray
    except ImportError:
        raise BatchError(INSTALL_HINT) from None
    return ray


def _worker_env(local: bool) -> dict[str, str]:
    """What every worker's numpy must see to compute the bytes this process would: one BLAS
    thread, and on this machine OpenBLAS's kernel as posegen_core chose it here (a worker may
    load numpy before posegen_core can choose; on a cluster each node chooses for its CPU)."""
    env = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    if local and os.environ.get("OPENBLAS_CORETYPE"):
        env["OPENBLAS_CORETYPE"] = os.environ["OPENBLAS_CORETYPE"]
    return env


class RayExecutor:
    """Shards as Ray tasks, at most a few per worker in flight (the driver's memory stays flat),
    retried on another worker when one dies. address None: a local cluster of `workers` CPUs."""

    def __init__(self, workers: int = 2, address: str | None = None) -> None:
        ray = _ray()
        env = {"env_vars": _worker_env(address is None)}
        if ray.is_initialized():
            ray.shutdown()
        if address is None:
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False, runtime_env=env,
                     configure_logging=False)
        else:
            ray.init(address=address, log_to_driver=False, runtime_env=env, configure_logging=False)
            workers = max(1, int(ray.cluster_resources().get("CPU", 1)))
        self.ray, self.workers = ray, workers
        self.task = ray.remote(num_cpus=1, max_retries=8, retry_exceptions=False)(run_shard)

    def map(self, job: Job, shards: Iterator[Shard]) -> Iterator[tuple[Shard, list[dict[str, str]]]]:
        ray = self.ray
        job_ref = ray.put(job)
        pending: dict[Any, Shard] = {}
        limit = 2 * self.workers
        for shard in shards:
            pending[self.task.remote(job_ref, shard)] = shard
            while len(pending) >= limit:
                yield from self._finished(pending)
        while pending:
            yield from self._finished(pending)

    def _finished(self, pending: dict[Any, Shard]) -> Iterator[tuple[Shard, list[dict[str, str]]]]:
        done, _ = self.ray.wait(list(pending), num_returns=1)
        for ref in done:
            shard = pending.pop(ref)
            try:
                yield shard, self.ray.get(ref)
            except self.ray.exceptions.RayTaskError as e:
                cause = e.as_instanceof_cause()
                if isinstance(cause, PoseGenError):
                    raise BatchError(f"shard {shard.number} ({shard.action}, from motion {shard.start}): {cause}") from None
                raise

    def close(self) -> None:
        self.ray.shutdown()


# ------------------------------------------------------------------ the driver

@contextlib.contextmanager
def _claimed(out: str) -> Iterator[None]:
    """One driver per output folder: .batch.lock holds its pid; one left by a killed driver is taken over."""
    path = os.path.join(out, LOCK_NAME)
    for _ in range(2):
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            try:
                with open(path, encoding="ascii") as f:
                    pid = int(f.read().strip() or 0)
                os.kill(pid, 0)
                alive = pid != os.getpid()
            except (OSError, ValueError):
                alive = False
            if alive:
                raise BatchError(f"another posegen batch is running into {out} (pid {pid}); wait for it or choose another "
                                 "--out") from None
            with contextlib.suppress(FileNotFoundError):
                os.unlink(path)
            continue
        with os.fdopen(fd, "w") as f:
            f.write(str(os.getpid()))
        try:
            yield
        finally:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(path)
        return
    raise BatchError(f"cannot claim {path}")


def _check_same_job(job: Job) -> None:
    """batch.job.json: written by the first run; a later run into the folder must be the same job."""
    from posegen_core._io import atomic_write

    path = os.path.join(job.out, JOB_NAME)
    spec = json.loads(json.dumps(job.spec))
    if os.path.exists(path):
        with open(path, encoding="utf-8") as f:
            before = json.load(f)
        changed = sorted(k for k in set(before) | set(spec) if before.get(k) != spec.get(k))
        if changed:
            k = changed[0]
            raise BatchError(f"{job.out} holds another job ({k}: {before.get(k)!r} there, {spec.get(k)!r} now); "
                             "run that job again to resume it, or choose another --out")
        return
    with atomic_write(path) as f:
        f.write((json.dumps(spec, indent=1, sort_keys=True) + "\n").encode())


def _recorded_shards(manifest: str, num_shards: int) -> bytearray:
    """A byte per shard: 1 where the manifest records it. What follows the last shard's end
    line (a shard's lines cut short by a killed driver; each shard's lines are written at once,
    so they are the file's tail) is cut off: that shard is made again and recorded once."""
    done = bytearray(num_shards)
    if not os.path.exists(manifest):
        return done
    good = end = 0
    with open(manifest, "rb") as f:
        for line in f:
            if not line.endswith(b"\n"):
                break
            try:
                record = json.loads(line)
            except ValueError:
                break
            end += len(line)
            if record.get("shard_done") is not None and 0 <= record["shard_done"] < num_shards:
                done[record["shard_done"]] = 1
                good = end
    with open(manifest, "r+b") as f:
        f.truncate(good)
    return done


def _clean_temporaries(out: str) -> None:
    """Temporary folders left by killed workers (names: .batch-*.partial)."""
    for folder in os.listdir(out):
        full = os.path.join(out, folder)
        if os.path.isdir(full) and not folder.startswith("."):
            for name in os.listdir(full):
                if name.startswith(TEMP_PREFIX) and name.endswith(".partial"):
                    shutil.rmtree(os.path.join(full, name), ignore_errors=True)


@dataclasses.dataclass
class Progress:
    total: int
    done: int = 0
    skipped: int = 0
    files: int = 0
    started: float = dataclasses.field(default_factory=time.monotonic)

    def line(self) -> str:
        elapsed = time.monotonic() - self.started
        made = self.done - self.skipped
        rate = made / elapsed if elapsed > 0 else 0.0
        eta = f", {(self.total - self.done) / rate:.0f} s left" if rate > 0 and self.done < self.total else ""
        return f"{self.done:,}/{self.total:,} motions ({100 * self.done / self.total:.1f}%), {rate:.1f}/s{eta}"


def run(job: Job, executor: Any, report: Callable[[Progress], None] | None = None, every: float = 2.0) -> Progress:
    """Run (or resume) the job into job.out with the executor; returns the final Progress.
    The manifest batch.manifest.jsonl gets, per finished shard, a line per file
    {"file", "sha256", "shard"} and then {"shard_done": n, "motions": k}."""
    from posegen_core._io import atomic_write

    os.makedirs(job.out, exist_ok=True)
    with _claimed(job.out):
        _check_same_job(job)
        manifest = os.path.join(job.out, MANIFEST_NAME)
        done = _recorded_shards(manifest, job.num_shards)
        progress = Progress(job.total)
        for number in range(job.num_shards):
            if done[number]:
                s = job.shard(number)
                progress.done += s.stop - s.start
        progress.skipped = progress.done
        last = 0.0

        def write_progress(final: bool = False) -> None:
            with atomic_write(os.path.join(job.out, PROGRESS_NAME)) as f:
                f.write((json.dumps({"total": job.total, "done": progress.done, "files": progress.files,
                                     "finished": final}) + "\n").encode())

        with open(manifest, "a", encoding="utf-8") as log:
            for shard, records in executor.map(job, job.shards(skip=lambda n: bool(done[n]))):
                lines = [json.dumps({**r, "shard": shard.number}) for r in records]
                lines.append(json.dumps({"shard_done": shard.number, "motions": shard.stop - shard.start}))
                log.write("\n".join(lines) + "\n")
                log.flush()
                progress.done += shard.stop - shard.start
                progress.files += len(records)
                now = time.monotonic()
                if now - last >= every:
                    last = now
                    os.fsync(log.fileno())
                    write_progress()
                    if report is not None:
                        report(progress)
        _clean_temporaries(job.out)
        write_progress(final=True)
        if report is not None:
            report(progress)
    return progress


def read_manifest(out: str) -> dict[str, str]:
    """{file: sha256} of a job folder's manifest."""
    files = {}
    with open(os.path.join(out, MANIFEST_NAME), encoding="utf-8") as f:
        for line in f:
            record = json.loads(line)
            if "file" in record:
                files[record["file"]] = record["sha256"]
    return files


def main(args: argparse.Namespace, bvh_options: Callable[[Any], Any], guide_options: Callable[[Any], Any]) -> int:
    """`posegen batch`: the CLI's handler (bvh_options, guide_options: the CLI's makers of the
    writers' options from the flags)."""
    args = merge_job_file(args, args._parser)
    if args.workers < 0:
        raise BatchError(f"--workers must be 0 (in this process, no Ray) or more, got {args.workers}")
    job = make_job(args, bvh_options(args), guide_options(args))
    executor: Any = InlineExecutor() if args.workers == 0 and args.address is None else RayExecutor(args.workers, args.address)
    quiet = args.quiet
    try:
        where = "in this process" if isinstance(executor, InlineExecutor) else \
            f"on Ray ({args.address or 'local'}, {executor.workers} workers)"
        if not quiet:
            print(f"posegen batch: {job.total:,} motions in {job.num_shards:,} shards {where} -> {job.out}",
                  file=sys.stderr, flush=True)
        progress = run(job, executor, None if quiet else lambda p: print("posegen batch: " + p.line(), file=sys.stderr,
                                                                         flush=True))
    finally:
        executor.close()
    print(os.path.join(job.out, MANIFEST_NAME))
    if not quiet:
        print(f"posegen batch: done, {progress.done - progress.skipped:,} motions made, {progress.skipped:,} "
              "already there", file=sys.stderr)
    return 0
