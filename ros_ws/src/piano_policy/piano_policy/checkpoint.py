"""Checkpoint files: atomic writes, safe loads, and the architecture check.

A checkpoint is a dict saved with ``torch.save`` and read back with
``torch.load(weights_only=True)`` only (tensors, numbers, strings, lists and dicts; nothing that
unpickles code). Its policy part names the observation layout, the network config and the
action size, so a loader refuses a checkpoint of another architecture or observation size with a
:class:`CheckpointError` instead of a shape error deep inside torch.
"""

import io
import os
import pickle
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

import torch

from piano_policy.config import ConfigError, from_dict
from piano_policy.layout import LayoutError, ObservationLayout
from piano_policy.networks import NetworkConfig

FORMAT = "piano_policy.checkpoint/1"
ZIP_MAGIC = b"PK\x03\x04"  # torch.save writes a zip archive


class CheckpointError(RuntimeError):
    """Raised when a checkpoint is unreadable, corrupt, or of another architecture."""


def atomic_write(path: str | os.PathLike, write: Callable[[IO[bytes]], None]) -> None:
    """Calls ``write`` on a temporary file next to ``path``, then renames it over ``path``.

    A reader, or a run killed meanwhile, sees either the old file or the complete new one.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex}.tmp")
    try:
        with temporary.open("xb") as file:  # "x" respects the umask, unlike mkstemp's 0600
            write(file)
            file.flush()
            os.fsync(file.fileno())
        os.replace(temporary, path)
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise


def atomic_torch_save(path: str | os.PathLike, obj: Any) -> None:
    """``torch.save`` of ``obj`` through :func:`atomic_write`.

    It serialises in memory and writes the bytes at once: torch's zip writer streaming into a
    Python file object once failed under load ("unexpected pos") while a sweep ran beside it.
    """
    buffer = io.BytesIO()
    torch.save(obj, buffer)
    atomic_write(path, lambda file: file.write(buffer.getbuffer()))


def save(path: str | os.PathLike, payload: dict[str, Any]) -> None:
    """Atomically saves a checkpoint dict (which must hold the policy part)."""
    atomic_torch_save(path, {"format": FORMAT, **payload})


def load(path: str | os.PathLike) -> dict[str, Any]:
    """Reads a checkpoint with ``weights_only=True`` onto the CPU.

    Raises:
        CheckpointError: missing, unreadable or not a checkpoint of this package, with a
            one-line reason of its own (torch's messages run over many lines).
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"no checkpoint at {path}")
    try:
        with path.open("rb") as file:
            magic = file.read(len(ZIP_MAGIC))
    except OSError as error:
        raise CheckpointError(f"cannot read checkpoint {path}: {error.strerror}") from None
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:  # torch raises many types for damaged files
        raise CheckpointError(_unloadable(path, magic, error)) from None
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise CheckpointError(f"{path} is not a {FORMAT} checkpoint")
    return payload


def _unloadable(path: Path, magic: bytes, error: Exception) -> str:
    """Why torch could not load the file at `path`, which starts with `magic`."""
    if not magic:
        return f"checkpoint {path} is empty"
    if magic != ZIP_MAGIC:
        return f"checkpoint {path} is not a torch checkpoint file"
    if isinstance(error, pickle.UnpicklingError):
        return f"checkpoint {path} holds objects other than tensors and plain data (refused)"
    return f"checkpoint {path} is a corrupt torch file (truncated or damaged)"


def policy_spec(
    payload: dict[str, Any],
    path,
    layout: ObservationLayout | None,
    network: NetworkConfig | None,
    action_dim: int | None = None,
) -> tuple[ObservationLayout, NetworkConfig, int]:
    """The checkpoint's (layout, network, action_dim), checked against the expected ones.

    Args:
        payload: a loaded checkpoint.
        path: its file, for messages.
        layout: the observation layout the caller will feed, or None to accept any.
        network: the architecture the caller expects, or None to accept any.
        action_dim: the action size the caller expects, or None to accept any.

    Raises:
        CheckpointError: the policy part is malformed or does not match.
    """
    try:
        saved_layout = ObservationLayout.from_dict(payload["layout"])
        saved_network = from_dict(NetworkConfig, payload["network"])
        saved_action_dim = int(payload["action_dim"])
    except (KeyError, TypeError, ValueError, LayoutError, ConfigError) as error:
        raise CheckpointError(f"{path} has no valid policy description: {error}") from None
    if action_dim is not None and action_dim != saved_action_dim:
        raise CheckpointError(
            f"{path} acts on {saved_action_dim} actuators, but these have {action_dim}"
        )
    if layout is not None and layout != saved_layout:
        raise CheckpointError(
            f"{path} is for observations of {saved_layout.describe()}, but these have "
            f"{layout.describe()}"
        )
    if network is not None and network != saved_network:
        differences = ", ".join(
            f"{name}={getattr(saved_network, name)!r} (expected {getattr(network, name)!r})"
            for name in NetworkConfig.__dataclass_fields__
            if getattr(saved_network, name) != getattr(network, name)
        )
        raise CheckpointError(f"{path} has another architecture: {differences}")
    return saved_layout, saved_network, saved_action_dim


def load_weights(module: torch.nn.Module, state: Any, path, what: str) -> None:
    """``module.load_state_dict(state)``, with a mismatch reported as a CheckpointError."""
    try:
        module.load_state_dict(state)
    except (RuntimeError, TypeError, AttributeError) as error:
        raise CheckpointError(f"{path}: the {what} weights do not fit: {error}") from None
