"""Work split across the processes of a ``torchrun`` launch: which drives are whose, and the
few collectives a sharded writer needs (over ``torch.distributed``: gloo on CPU, NCCL on GPUs).

``Shards()`` is the single process (rank 0 of 1): every call is then a plain local call, so one
code path serves ``drivefail evaluate`` and ``torchrun … -m drivefail_core.cli evaluate``.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from .errors import DrivefailError


@dataclass(frozen=True)
class Shards:
    rank: int = 0
    world: int = 1

    @classmethod
    def from_env(cls) -> "Shards":
        """This process's place in a torchrun launch (the process group is set up once, by
        ``training.setup_distributed``); a plain run is ``Shards()``."""
        from .training import setup_distributed

        d = setup_distributed()
        return cls(d.rank, d.world)

    def block(self, sizes: Sequence[int]) -> slice:
        """This rank's contiguous block of items of the given sizes (frames per drive): blocks
        in rank order, of about equal total size, so that rank r's rows follow rank r−1's and the
        concatenation is the single-process order."""
        cum = np.concatenate(([0], np.cumsum(np.asarray(sizes, dtype=np.float64))))
        total = cum[-1]
        targets = total * np.arange(1, self.world) / self.world
        hi = np.minimum(np.searchsorted(cum, targets), len(cum) - 1)
        lo = np.maximum(hi - 1, 0)
        inner = np.where(targets - cum[lo] <= cum[hi] - targets, lo, hi)  # the nearest edge
        edges = np.maximum.accumulate(np.concatenate(([0], inner, [len(sizes)])))
        return slice(int(edges[self.rank]), int(edges[self.rank + 1]))

    def all_gather(self, obj) -> list:
        """Every rank's ``obj`` (a picklable value), in rank order."""
        if self.world == 1:
            return [obj]
        import torch.distributed as dist

        out = [None] * self.world
        dist.all_gather_object(out, obj)
        return out

    def broadcast(self, obj):
        """Rank 0's ``obj`` on every rank (a picklable value)."""
        if self.world == 1:
            return obj
        import torch.distributed as dist

        box = [obj]
        dist.broadcast_object_list(box, src=0)
        return box[0]

    def run_all(self, fn: Callable, *args) -> BaseException | None:
        """Run ``fn(*args)`` here, then agree with every rank on whether all succeeded. Returns
        None when all did, this rank's own exception when it failed, else a DrivefailError
        naming the ranks that failed — never raises, so no rank is left waiting in a collective.
        """
        err: BaseException | None = None
        try:
            fn(*args)
        except Exception as e:  # noqa: BLE001 - handed back to the caller
            err = e
        if self.world == 1:
            return err
        import torch.distributed as dist

        flags = [None] * self.world
        dist.all_gather_object(flags, err is None)
        failed = [r for r, ok in enumerate(flags) if not ok]
        if err is None and failed:
            err = DrivefailError(f"rank(s) {', '.join(map(str, failed))} of {self.world} failed; "
                                 "see their error above")
        return err
