"""Versioned, memory-mappable shards of samples and the manifest that lists them.

Layout of a dataset folder:
    manifest.json                                  schema version, generator config, shard list, counts
    shards/<split>/<scene>/shard-<index>/<field>.npy one array per DrivingSample field, leading axis N
    shards/<split>/<scene>/shard-<index>/meta.json    seeds, counts, rejected episodes, sha256 per file

A shard is written into a temporary folder and renamed into place, so a shard folder that exists is
complete. The raster is stored bit-packed ("raster_bits", (N, C, H*W/8) uint8) and unpacked on read.
"""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import uuid
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cogad.sim.raster import BevSpec
from cogad.dataset.sample import SAMPLE_FIELDS, DrivingSample

SCHEMA_VERSION = 4  # 2: agents_nearby_mask, causal ego_state, seed ranges; 3: the route command; 4: route points
MANIFEST_NAME = "manifest.json"
META_NAME = "meta.json"
RASTER_FILE = "raster_bits"


class DatasetError(RuntimeError):
    """A dataset folder, manifest or shard that cannot be used; the message says what to do."""


def write_json_atomic(path: Path, payload: dict) -> Path:
    """Write JSON through a temporary file (unique, so parallel writers never share one) and an atomic
    rename. Returns the path. The data engine and every evaluation output write through it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex}.tmp")
    tmp.write_text(json.dumps(payload, indent=2, sort_keys=True) + "\n")
    os.replace(tmp, path)
    return path


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def shard_dir(root: Path, split: str, scene: str, index: int) -> Path:
    return Path(root) / "shards" / split / scene / f"shard-{index:05d}"


def stack_samples(samples: list[DrivingSample], raster_shape: tuple[int, int, int]) -> dict[str, np.ndarray]:
    """Column arrays of a list of samples, raster bit-packed. An empty list gives empty arrays."""
    c, h, w = raster_shape
    if not samples:
        raise ValueError("stack_samples needs at least one sample; write empty shards with empty_columns")
    columns = {name: np.stack([getattr(s, name) for s in samples]) for name in SAMPLE_FIELDS if name != "raster"}
    raster = np.stack([s.raster for s in samples]).reshape(len(samples), c, h * w)
    columns[RASTER_FILE] = np.packbits(raster, axis=-1)
    return columns


def empty_columns(template: dict[str, tuple[tuple[int, ...], str]]) -> dict[str, np.ndarray]:
    return {name: np.zeros((0, *shape), dtype=dtype) for name, (shape, dtype) in template.items()}


def write_shard(directory: Path, columns: dict[str, np.ndarray], meta: dict) -> dict:
    """Write one shard atomically and return its meta (with file checksums)."""
    directory = Path(directory)
    directory.parent.mkdir(parents=True, exist_ok=True)
    tmp = directory.with_name(f".tmp-{directory.name}-{uuid.uuid4().hex[:8]}")
    tmp.mkdir()
    files = {}
    for name, array in sorted(columns.items()):
        path = tmp / f"{name}.npy"
        np.save(path, np.ascontiguousarray(array), allow_pickle=False)
        files[name] = {"sha256": _sha256(path), "shape": list(array.shape), "dtype": str(array.dtype)}
    meta = {**meta, "schema_version": SCHEMA_VERSION, "files": files}
    (tmp / META_NAME).write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n")
    if directory.exists():  # an outdated shard (other seeds) is replaced whole
        shutil.rmtree(directory)
    os.replace(tmp, directory)
    return meta


def read_shard_meta(directory: Path) -> dict | None:
    """The meta of a complete shard, or None when the shard is absent or unreadable."""
    try:
        meta = json.loads((Path(directory) / META_NAME).read_text())
    except (OSError, ValueError):
        return None
    return meta if meta.get("schema_version") == SCHEMA_VERSION else None


def remove_partial_shards(root: Path) -> int:
    """Delete the temporary folders an interrupted run left behind. Returns how many."""
    count = 0
    for tmp in Path(root).glob("shards/*/*/.tmp-*"):
        shutil.rmtree(tmp, ignore_errors=True)
        count += 1
    return count


class IncompleteDatasetWarning(UserWarning):
    """A dataset whose manifest says its generation did not finish."""


def load_manifest(root: Path) -> dict:
    root = Path(root)
    path = root / MANIFEST_NAME
    if not path.is_file():
        raise DatasetError(f"{path}: no manifest; generate the dataset with `cogad data generate --out {root}`")
    try:
        manifest = json.loads(path.read_text())
    except ValueError as exc:
        raise DatasetError(f"{path}: manifest is not valid JSON ({exc}); rerun `cogad data generate --out {root}` to rebuild it") from None
    version = manifest.get("schema_version")
    if version != SCHEMA_VERSION:
        raise DatasetError(
            f"{path}: schema version {version}, this code reads version {SCHEMA_VERSION}; "
            f"regenerate the dataset into a new folder with `cogad data generate`")
    return manifest


def check_readable(root: Path, splits: tuple[str, ...] | None = None, allow_incomplete: bool = False) -> dict:
    """The manifest of a dataset a command may read: complete (unless allow_incomplete) and holding
    samples in each of `splits` (default: in at least one split). Raises DatasetError naming the fix."""
    root = Path(root)
    manifest = load_manifest(root)
    if manifest.get("complete") is False and not allow_incomplete:
        raise DatasetError(f"{root}: the dataset is incomplete (its generation stopped before every shard was "
                           f"written); rerun the same `cogad data generate --out {root}` command to finish it, or pass "
                           f"--allow-incomplete to read what is there")
    counts = {name: entry["samples"] for name, entry in manifest["splits"].items()}
    for split in splits or ():
        if split not in counts:
            raise DatasetError(f"{root}: no split {split!r}; it has {', '.join(counts) or 'none'}")
        if counts[split] == 0:
            raise DatasetError(f"{root}: split {split!r} holds no samples (every episode was kept out, or none was "
                               f"asked for); generate more episodes for it")
    if not splits and not any(counts.values()):
        raise DatasetError(f"{root} holds no samples; generate it with episodes in at least one split")
    return manifest


@dataclass
class _OpenShard:
    directory: Path
    columns: dict[str, np.ndarray]
    size: int


class ShardReader:
    """Random access to the samples of one split, memory-mapped.

    verify: also check every file's sha256 against its meta (reads every byte once).
    """

    def __init__(self, root: Path, split: str, verify: bool = False):
        self.root = Path(root)
        self.split = split
        self.verify = verify
        self.manifest = load_manifest(self.root)
        if self.manifest.get("complete") is False:
            # an interrupted generation: what is there reads fine, but it is not the dataset asked for
            warnings.warn(f"{self.root}: the dataset is incomplete (its generation stopped before every shard was "
                          f"written); rerun the same `cogad data generate --out {self.root}` command to finish it",
                          IncompleteDatasetWarning, stacklevel=2)
        splits = self.manifest["splits"]
        if split not in splits:
            raise DatasetError(f"{self.root}: no split {split!r}; it has {', '.join(splits) or 'none'}")
        self.bev_spec = BevSpec.from_json(self.manifest["generator"]["bev"])
        self.raster_shape = (len(self.manifest["channel_names"]), self.bev_spec.height, self.bev_spec.width)
        self._open()

    def _open(self) -> None:
        self._shards: list[_OpenShard] = []
        self.verified_files = 0  # files whose sha256 was checked (with verify)
        for entry in self.manifest["shards"]:
            if entry["split"] != self.split or entry["samples"] == 0:
                continue
            self._shards.append(self._open_shard(self.root / entry["path"], entry))
        sizes = np.array([s.size for s in self._shards], dtype=np.int64)
        self._offsets = np.concatenate([[0], np.cumsum(sizes)])

    def _open_shard(self, directory: Path, entry: dict) -> _OpenShard:
        fix = f"delete {directory} and rerun `cogad data generate` with the same arguments (it resumes)"
        meta = read_shard_meta(directory)
        if meta is None:
            raise DatasetError(f"{directory}: shard missing or its {META_NAME} unreadable; {fix}")
        if meta["samples"] != entry["samples"]:
            raise DatasetError(f"{directory}: holds {meta['samples']} samples, manifest says {entry['samples']}; {fix}")
        columns = {}
        for name, info in meta["files"].items():
            path = directory / f"{name}.npy"
            try:
                array = np.load(path, mmap_mode="r", allow_pickle=False)
            except (OSError, ValueError) as exc:
                raise DatasetError(f"{path}: cannot be read ({exc}); {fix}") from None
            if list(array.shape) != info["shape"] or str(array.dtype) != info["dtype"]:
                raise DatasetError(f"{path}: shape {array.shape} {array.dtype}, meta says {info['shape']} {info['dtype']}; {fix}")
            if self.verify:
                if _sha256(path) != info["sha256"]:
                    raise DatasetError(f"{path}: checksum mismatch (corrupted); {fix}")
                self.verified_files += 1
            columns[name] = array
        missing = (set(SAMPLE_FIELDS) - {"raster"} | {RASTER_FILE}) - set(columns)
        if missing:
            raise DatasetError(f"{directory}: missing fields {sorted(missing)}; {fix}")
        return _OpenShard(directory, columns, int(meta["samples"]))

    def __len__(self) -> int:
        return int(self._offsets[-1])

    def __getstate__(self):
        # memory maps are reopened in a worker process instead of being copied into the pickle
        state = self.__dict__.copy()
        state.pop("_shards", None)
        state.pop("_offsets", None)
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)
        self._open()

    def column(self, name: str) -> np.ndarray:
        """One field over the whole split, concatenated (loads it)."""
        return np.concatenate([np.asarray(s.columns[name]) for s in self._shards]) if self._shards else np.zeros(0)

    def __getitem__(self, index: int) -> DrivingSample:
        if not -len(self) <= index < len(self):
            raise IndexError(f"sample {index} out of range for {len(self)} samples")
        index %= len(self)
        shard_index = int(np.searchsorted(self._offsets, index, side="right") - 1)
        shard = self._shards[shard_index]
        row = index - int(self._offsets[shard_index])
        c, h, w = self.raster_shape
        bits = np.asarray(shard.columns[RASTER_FILE][row])
        raster = np.unpackbits(bits, axis=-1, count=h * w).reshape(c, h, w).astype(bool)
        values = {name: np.array(shard.columns[name][row]) for name in SAMPLE_FIELDS if name != "raster"}
        return DrivingSample(raster=raster, **values)
