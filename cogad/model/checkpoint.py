"""Checkpoints: weights in safetensors (no pickled code), the config as JSON, the trainer's state for
resuming; each written to a temporary folder and swapped in, so a crash never leaves half a file.

Layout of a checkpoint folder:
    model.safetensors   every parameter and buffer of the CogAD network
    config.json         {"format": 1, "model": ModelConfig fields, "weights_sha256": hex digest of
                        model.safetensors (checked on every load), "meta": {...}}
    trainer_state.pt    optimiser, schedule, step and RNG state (plain tensors and numbers, loaded
                        with weights_only=True); absent in exported checkpoints
"""
from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import torch
from safetensors.torch import load_file, save_file

from cogad.model.config import ConfigError, ModelConfig
from cogad.model.network import CogAD

FORMAT = 1
WEIGHTS = "model.safetensors"
CONFIG = "config.json"
TRAINER_STATE = "trainer_state.pt"


class CheckpointError(ValueError):
    """A checkpoint is missing, damaged, or does not fit the model; the message says which and why."""


def weights_digest(path: str | Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def save_checkpoint(folder: str | Path, model: CogAD, meta: dict | None = None, trainer_state: dict | None = None) -> Path:
    folder = Path(folder)
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = folder.with_name(folder.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    state = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    save_file(state, str(tmp / WEIGHTS))
    (tmp / CONFIG).write_text(json.dumps({"format": FORMAT, "model": model.config.to_json(),
                                          "weights_sha256": weights_digest(tmp / WEIGHTS), "meta": meta or {}},
                                         indent=1))
    if trainer_state is not None:
        torch.save(trainer_state, tmp / TRAINER_STATE)
    old = folder.with_name(folder.name + ".old")
    shutil.rmtree(old, ignore_errors=True)
    if folder.exists():
        folder.rename(old)
    tmp.rename(folder)
    shutil.rmtree(old, ignore_errors=True)
    return folder


def read_config(folder: str | Path) -> tuple[ModelConfig, dict]:
    """(ModelConfig, meta) of a checkpoint folder."""
    config, values = _read_config_file(folder)
    return config, values.get("meta", {})


def _read_config_file(folder: str | Path) -> tuple[ModelConfig, dict]:
    """(ModelConfig, every field of config.json), each problem named."""
    path = Path(folder) / CONFIG
    if not path.exists():
        raise CheckpointError(f"{folder} is not a checkpoint: {CONFIG} is missing (expected {WEIGHTS} and {CONFIG})")
    try:
        values = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise CheckpointError(f"{path} is not valid JSON ({exc}); the checkpoint is damaged") from None
    if values.get("format") != FORMAT:
        raise CheckpointError(f"{path} has format {values.get('format')!r}, this code reads format {FORMAT}")
    try:
        return ModelConfig.from_json(values["model"]), values
    except (ConfigError, KeyError, TypeError) as exc:
        raise CheckpointError(f"{path}: bad model config ({exc})") from None


def _config_differences(a: ModelConfig, b: ModelConfig) -> list[str]:
    ja, jb = a.to_json(), b.to_json()
    return [f"{k}: checkpoint {ja[k]!r} vs model {jb[k]!r}" for k in ja if ja[k] != jb[k]]


def load_weights(folder: str | Path, model: CogAD, new_tensors: tuple[str, ...] = ()) -> None:
    """Load a checkpoint's weights into model, strictly; a mismatch names the config fields and the
    tensors that differ. new_tensors: prefixes of the model's tensors the checkpoint may lack (an
    option a fine-tune adds, cogad.model.network.ADDABLE_OPTIONS); they keep their initialisation."""
    folder = Path(folder)
    saved_config, values = _read_config_file(folder)
    weights = folder / WEIGHTS
    if not weights.exists():
        raise CheckpointError(f"{folder}: {WEIGHTS} is missing")
    expected = values.get("weights_sha256")
    if expected is not None and weights_digest(weights) != expected:
        raise CheckpointError(f"{weights} does not match the sha256 its {CONFIG} records: the file is damaged or was "
                              f"replaced; copy the checkpoint folder again")
    try:
        state = load_file(str(weights))
    except Exception as exc:  # safetensors raises its own error types for damaged files
        raise CheckpointError(f"{weights} cannot be read ({exc}); the file is damaged or not safetensors") from None
    config_diff = _config_differences(saved_config, model.config)
    own = model.state_dict()
    missing = sorted(k for k in set(own) - set(state) if not k.startswith(new_tensors))
    unexpected = sorted(set(state) - set(own))
    shapes = [f"{k}: checkpoint {tuple(state[k].shape)} vs model {tuple(own[k].shape)}"
              for k in sorted(set(own) & set(state)) if state[k].shape != own[k].shape]
    if missing or unexpected or shapes:
        lines = [f"checkpoint {folder} does not fit this model."]
        if config_diff:
            lines.append("config differences: " + "; ".join(config_diff))
        if missing:
            lines.append(f"missing tensors ({len(missing)}): {missing[:6]}")
        if unexpected:
            lines.append(f"unexpected tensors ({len(unexpected)}): {unexpected[:6]}")
        if shapes:
            lines.append(f"shape mismatches ({len(shapes)}): {shapes[:6]}")
        lines.append("build the model from the checkpoint's own config (load_model) or pick a matching checkpoint")
        raise CheckpointError("\n".join(lines))
    model.load_state_dict(state, strict=not new_tensors)


def load_model(folder: str | Path, device: str | torch.device = "cpu") -> tuple[CogAD, dict]:
    """(model in eval mode built from the checkpoint's config, meta)."""
    config, meta = read_config(folder)
    model = CogAD(config)
    load_weights(folder, model)
    return model.to(device).eval(), meta


def load_trainer_state(folder: str | Path) -> dict | None:
    path = Path(folder) / TRAINER_STATE
    if not path.exists():
        return None
    return torch.load(path, map_location="cpu", weights_only=True)
