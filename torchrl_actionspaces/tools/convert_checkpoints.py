"""Rewrite old checkpoints (numpy arrays, TensorDicts) as tensors and plain data, in place.

    python -m torchrl_actionspaces.tools.convert_checkpoints PATH [PATH ...]

Each PATH is a checkpoint file or a directory, whose `checkpoints/ckpt_*.pt` files at any
depth are converted (a run, a seed directory, a sweep's root). Such a checkpoint held
numpy arrays (a world's physics state, numpy's RNG key) and a TensorDict (the
collector's carried step); they become tensors of the same dtype and values and a
dict of tensors (`runs.to_plain`), what checkpoints hold now. The old file is read with
`torch.load(weights_only=True)` and only numpy's array and numeric dtype classes and
TensorDict allowed besides, so a file holding anything else (code to run, say) is
refused, not converted, and nothing in it runs. Files already plain are left as they
are; a corrupt file (random bytes, cut short) is reported as corrupt; a seed that a
process is training is refused.
"""

from __future__ import annotations

import argparse
import os
import pickle
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict
from tensordict._reductions import _make_td

from torchrl_actionspaces.cli import run_cli
from torchrl_actionspaces.errors import InputError, MissingInputError
from torchrl_actionspaces.training.runs import (
    UnsafeCheckpointError,
    load_checkpoint,
    refusal,
    run_dir_holder,
    to_plain,
)

NUMERIC_DTYPES = (
    np.bool_,
    np.int8,
    np.int16,
    np.int32,
    np.int64,
    np.uint8,
    np.uint16,
    np.uint32,
    np.uint64,
    np.float16,
    np.float32,
    np.float64,
)
# what the unpickler may build from an old checkpoint besides tensors and plain data:
# numpy's array reconstructor (the function an array pickles as), arrays of numeric
# dtypes, TensorDicts
OLD_FORMAT_GLOBALS = [
    np.empty(0).__reduce__()[0],
    np.ndarray,
    np.dtype,
    *(type(np.dtype(t)) for t in NUMERIC_DTYPES),
    _make_td,
    TensorDict,
]


def checkpoint_files(path: Path) -> list[Path]:
    """`path` if it is a file, else every `checkpoints/ckpt_*.pt` under it."""
    if path.is_file():
        return [path]
    if not path.is_dir():
        raise MissingInputError(f"{path} is neither a checkpoint nor a directory")
    return sorted(path.rglob("checkpoints/ckpt_*.pt"))


def convert(path: Path) -> bool:
    """Rewrite checkpoint `path` as tensors and plain data (atomically); False when it
    already is. InputError when it holds objects an old checkpoint did not."""
    try:
        load_checkpoint(path)
        return False
    except UnsafeCheckpointError:
        pass
    holder = run_dir_holder(path.parent.parent)
    if holder is not None:
        raise InputError(f"{path.parent.parent} is being trained by {holder}: convert it after")
    try:
        with torch.serialization.safe_globals(OLD_FORMAT_GLOBALS):
            payload = torch.load(path, weights_only=True)
    except pickle.UnpicklingError as error:
        raise InputError(
            f"{path} holds objects that checkpoints of this project never held "
            f"({refusal(error)}): "
            "not converted, and nothing in it was run"
        ) from None
    tmp = path.with_suffix(".pt.tmp")
    with open(tmp, "wb") as f:
        torch.save(to_plain(payload), f)
        f.flush()
        os.fsync(f.fileno())
    load_checkpoint(tmp)  # plain now: loads as every checkpoint is loaded
    os.replace(tmp, path)
    return True


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m torchrl_actionspaces.tools.convert_checkpoints",
        description=__doc__.split("\n\n")[0],
    )
    parser.add_argument("paths", nargs="+", type=Path, help="checkpoint files or directories")
    args = parser.parse_args(argv)
    files = [file for path in args.paths for file in checkpoint_files(path)]
    if not files:
        raise MissingInputError(f"no checkpoints/ckpt_*.pt under {', '.join(map(str, args.paths))}")
    converted = sum(convert(file) for file in files)
    print(f"converted {converted} checkpoint(s); {len(files) - converted} already plain")
    return 0


if __name__ == "__main__":
    run_cli(main)
