"""Memory and time of poe's chunked torch Chamfer vs a dense ``torch.cdist`` Chamfer, same run.

    python benchmarks/chamfer_memory.py [--batch 32] [--points 3000]

Peak memory is the growth of the process's maximum resident set size (ru_maxrss), measured for
poe first (the dense reference can only raise the maximum afterwards).
"""

from __future__ import annotations

import argparse
import gc
import resource
import time


def _peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--batch", type=int, default=32)
    p.add_argument("--points", type=int, default=3000)
    args = p.parse_args()
    import torch

    from poe.eval.chamfer_torch import chamfer_distance

    torch.manual_seed(0)
    B, N = args.batch, args.points
    x = (torch.randn(B, N, 3) * 30).requires_grad_(True)
    y = (torch.randn(B, N, 3) * 30).requires_grad_(True)
    chamfer_distance(x[:1, :10], y[:1, :10]).backward()  # library allocations into the baseline
    x.grad = y.grad = None
    gc.collect()
    base = _peak_mb()
    t0 = time.perf_counter()
    loss = chamfer_distance(x, y)
    loss.backward()
    t_poe = time.perf_counter() - t0
    mem_poe = _peak_mb() - base
    g_poe = x.grad.clone()
    x.grad = None
    del loss
    gc.collect()
    base = _peak_mb()
    t0 = time.perf_counter()
    d = torch.cdist(x, y, compute_mode="donot_use_mm_for_euclid_dist") ** 2  # exact, not |x|^2+|y|^2-2xy
    dense = d.min(dim=2).values.mean() + d.min(dim=1).values.mean()
    dense.backward()
    t_dense = time.perf_counter() - t0
    mem_dense = _peak_mb() - base
    err = float((x.grad - g_poe).abs().max())
    print(f"squared bidirectional Chamfer, batch {B} x {N} x {N} points, float32, forward + backward")
    print(f"  poe chunked : {t_poe:6.2f} s, peak memory +{mem_poe:7.0f} MB")
    print(f"  dense cdist : {t_dense:6.2f} s, peak memory +{mem_dense:7.0f} MB "
          f"(the (B, N, N) distance tensor alone is {B * N * N * 4 / 1e6:.0f} MB)")
    print(f"  ratio poe / dense: time {t_poe / t_dense:.2f}, memory {mem_poe / max(mem_dense, 1e-9):.3f}; "
          f"max gradient difference {err:.2e}")


if __name__ == "__main__":
    main()
