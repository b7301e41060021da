"""Reading a torch file a user gave us: tensors only (``weights_only``), errors by kind."""
from __future__ import annotations

from pathlib import Path

import torch

from ..errors import BadDataError, NotFoundError


def load_torch_file(path, what: str, hint: str = ""):
    """``torch.load(path, weights_only=True)`` on the CPU. NotFoundError when ``path`` is
    missing ("<path>: <what> not found<hint>"), BadDataError when it cannot be read."""
    path = Path(path)
    if not path.is_file():
        raise NotFoundError(f"{path}: {what} not found{hint}")
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - any unreadable file is the user's error to fix
        raise BadDataError(f"{path}: not a readable {what} ({_reason(e)})", path=path) from e


def _reason(e: Exception) -> str:
    """One short line: torch's own message runs over many lines of advice that do not apply."""
    first = (str(e).strip().splitlines() or [type(e).__name__])[0]
    if first.startswith("Weights only load failed"):
        return "damaged, or it holds more than tensors"
    return first.split(". ")[0][:200]
