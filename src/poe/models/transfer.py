"""Fine-tuning: a POE-M run starts from another run's key-point network (``init.from_run``).

The source run (trained on the twin: default, calibrated or randomised) gives the network's
weights and, with ``init.keep_normalization``, its input / target standardisation; the new run
then trains on the robot samples with the usual early stopping on their validation split
(``train.patience``). ``init.freeze = "hidden"`` trains the output layer only.
"""

from __future__ import annotations

import logging
from pathlib import Path

logger = logging.getLogger(__name__)

__all__ = ["start_from_run", "freeze_hidden"]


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


def start_from_run(model, init) -> None:
    """Load ``init.from_run``'s key-point regressor into POE-M ``model`` (after its ``begin_fit``).

    Raises ValueError when the source is not a POE-M run or its inputs differ (feature settings,
    microphones, key points used).
    """
    src = type(model).load(Path(init.from_run))   # ValueError naming the kind when it is not POE-M
    if src.regressor.input_dim != model.regressor.input_dim:
        raise ValueError(f"init.from_run: {init.from_run} takes {src.regressor.input_dim} input values, this run "
                         f"{model.regressor.input_dim} (other feature settings or microphones)")
    model.regressor.load_state_dict(src.regressor.state_dict())
    if init.freeze == "hidden":
        n = freeze_hidden(model.regressor.net)
        logger.info("init: %d hidden-layer weights of %s frozen", n, init.from_run)
    logger.info("init: POE-M key-point network from %s", init.from_run)
