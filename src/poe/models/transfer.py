"""Fine-tuning: a run starts from another run's trained network (``init.from_run``).

POE-M (its key-point network) and POE-DeepSoRo (encoder and folding decoder). The source run
(trained on the twin: default, calibrated or randomised) gives the network's weights and, with
``init.keep_normalization``, its input (and, for POE-M, target) standardisation; the new run then
trains on the robot samples. ``init.select: cv`` (default): learning rate and epochs chosen by
cross-validation over whole trajectories, then one training on all of them
(:mod:`poe.models.finetune_select`). ``init.select: split``: the usual early stopping on the
validation part of the training split (``train.patience``, :func:`poe.models.loop.train_loop`: best
validation state restored). With ``init.keep_start`` (default) the loaded weights are epoch 0 of
either: when no epoch beats their held-out loss, they are kept bit-identically.

``init.freeze`` (docs/calibration.md, "Transfer"):

- ``"none"``: every weight trains;
- ``"hidden"``: only the network's output layer trains (POE-M: the last Linear of the key-point
  MLP; DeepSoRo: the last Linear of the fold MLP);
- ``"encoder"`` (DeepSoRo): the audio encoder keeps the source's weights, the decoder trains;
- ``"decoder"`` (DeepSoRo): the decoder (point MLP and fold) keeps them, the encoder trains.
"""

from __future__ import annotations

import logging
from pathlib import Path

from .config import FREEZE_OPTIONS

logger = logging.getLogger(__name__)

__all__ = ["FREEZE_OPTIONS", "check_source", "start_from_run", "freeze_hidden", "freeze_modules"]

def check_source(init) -> Path:
    """The run directory of ``init.from_run``; FileNotFoundError (one line) when it is not a saved run."""
    path = Path(init.from_run)
    if not (path / "model.json").is_file() or not (path / "checkpoint.pt").is_file():
        raise FileNotFoundError(f"init.from_run: {path} is not a finished run directory (no model.json and "
                                f"checkpoint.pt there); train the source run first")
    return path


def freeze_hidden(net) -> int:
    """Stop gradients of every parameter of ``net`` but its last ``torch.nn.Linear``; returns how many."""
    import torch

    linears = [m for m in net.modules() if isinstance(m, torch.nn.Linear)]
    keep = {id(p) for p in linears[-1].parameters()} if linears else set()
    frozen = 0
    for p in net.parameters():
        if id(p) not in keep:
            p.requires_grad_(False)
            frozen += p.numel()
    return frozen


def freeze_modules(*modules) -> int:
    """Stop gradients of every parameter of ``modules``; returns how many values."""
    frozen = 0
    for m in modules:
        for p in m.parameters():
            p.requires_grad_(False)
            frozen += p.numel()
    return frozen


def _check_inputs(init, src_dim: int, dim: int) -> None:
    if src_dim != dim:
        raise ValueError(f"init.from_run: {init.from_run} takes {src_dim} input values, this run "
                         f"{dim} (other feature settings or microphones)")


def start_from_run(model, init) -> None:
    """Load ``init.from_run``'s network into ``model`` (POE-M after its ``begin_fit``, POE-DeepSoRo
    after its ``_build``) and apply ``init.freeze``.

    Raises FileNotFoundError for a directory that is not a run, ValueError when the source is
    another model kind or its inputs differ (feature settings, microphones, key points used).
    """
    path = check_source(init)
    src = type(model).load(path)   # ValueError naming the kind when it is another model
    if model.kind == "poem":
        _check_inputs(init, src.regressor.input_dim, model.regressor.input_dim)
        model.regressor.load_state_dict(src.regressor.state_dict())
        frozen = freeze_hidden(model.regressor.net) if init.freeze == "hidden" else 0
        what = "key-point network"
    elif model.kind == "deepsoro":
        _check_inputs(init, src.net.input_dim, model.net.input_dim)
        try:
            model.net.load_state_dict(src.net.state_dict())
        except RuntimeError as exc:
            raise ValueError(f"init.from_run: {path}'s network does not match this run's deepsoro section: "
                             f"{' '.join(str(exc).split())[:200]}") from exc
        if init.keep_normalization:
            model.x_norm = src.x_norm
        net = model.net
        frozen = {"none": lambda: 0, "hidden": lambda: freeze_hidden(net),
                  "encoder": lambda: freeze_modules(net.encoder),
                  "decoder": lambda: freeze_modules(net.point_mlp, net.fold)}[init.freeze]()
        what = "encoder-decoder"
    else:  # RunConfig refuses other kinds before training
        raise ValueError(f"init.from_run: fine-tuning is implemented for {sorted(FREEZE_OPTIONS)}, got {model.kind!r}")
    if frozen:
        logger.info("init: %d weights of %s frozen (init.freeze=%s)", frozen, path, init.freeze)
    logger.info("init: %s %s from %s", model.kind, what, path)
