"""A fingerprint of the float kernels: hashes of the artifact's own operations on fixed inputs.

Two machines whose fingerprints agree compute the same bits for these operations; run
`artifact numerics --probe --json` on both and compare. Each entry is one library's part
of the work, at the shapes the learners use (6000-row batches, 64-unit layers, 6 actions):

- `torch_*`: matrix products, `linear`, `tanh`, `exp`, `log_softmax` and a backward pass (MKL and ATen);
- `numpy_*`: the world's maths (sin, cos, arctan2, hypot on float64);
- `numba_lidar`: the fast lidar's compiled caster on one room;
- `physx_free`, `physx_contact`: 300 steps of four robots driving in finalEnv, hashed up to
  the first contact and over all steps (PhysX solves contacts with the CPU's approximate
  reciprocal instructions, whose bits differ between CPU designs, so the two are kept apart).
"""

from __future__ import annotations

import hashlib
from typing import Any

KERNEL_KEYS = ("torch_mm_64", "torch_mm_6", "torch_linear", "torch_tanh", "torch_exp", "torch_log_softmax",
               "torch_backward", "numpy_trig", "numpy_hypot", "numba_lidar")
"""The entries that the numerics pin decides (PhysX's are reported, not pinned)."""


def _h(array: Any) -> str:
    import numpy as np

    return hashlib.sha256(np.ascontiguousarray(array).tobytes()).hexdigest()[:16]


def probe(world: bool = True) -> dict[str, str]:
    """The fingerprint (entry -> 16 hex digits); `world=False` leaves out the world's entries
    (the numba lidar and PhysX), which need SAPIEN."""
    import numpy as np
    import torch

    torch.set_num_threads(1)
    g = torch.Generator().manual_seed(0)
    x = torch.randn(6000, 64, generator=g)
    w64, w6, b = torch.randn(64, 64, generator=g) / 8, torch.randn(64, 6, generator=g) / 8, torch.randn(64, generator=g)
    out = {
        "torch_mm_64": _h((x @ w64).numpy()),
        "torch_mm_6": _h((x @ w6).numpy()),
        "torch_linear": _h(torch.nn.functional.linear(x, w64, b).numpy()),
        "torch_tanh": _h(torch.tanh(x).numpy()),
        "torch_exp": _h(torch.exp(x).numpy()),
        "torch_log_softmax": _h(torch.log_softmax(x @ w6, -1).numpy()),
    }
    xg = x.clone().requires_grad_()
    torch.tanh(xg @ w64).sum().backward()
    out["torch_backward"] = _h(xg.grad.numpy())
    v = np.random.default_rng(0).standard_normal(100_000)
    out["numpy_trig"] = _h(np.stack([np.sin(v), np.cos(v), np.arctan2(v, v[::-1])]))
    out["numpy_hypot"] = _h(np.hypot(v, v[::-1]))
    if world:
        out.update(_world_entries())
    return out


def _lidar_entry() -> dict[str, str]:
    import numpy as np

    from safenav.preset import get_preset
    from safenav.room import get_room
    from safenav.world import NavWorld

    w = NavWorld([get_room("finalEnv")], get_preset("paper"), shortest_paths=False)
    poses = np.column_stack([np.linspace(-20, 20, 64), np.linspace(-15, 15, 64), np.linspace(-3, 3, 64)])
    dist, _ = w.caster.cast(poses, w.beam_angles, np.zeros(64, np.int64))
    return {"numba_lidar": _h(dist)}


def _world_entries() -> dict[str, str]:
    import numpy as np

    from safenav.preset import get_preset
    from safenav.room import get_room
    from safenav.world import NavWorld

    out = _lidar_entry()
    w = NavWorld([get_room("finalEnv")] * 4, get_preset("paper"), shortest_paths=False)
    actions = np.random.default_rng(0).integers(0, len(get_preset("paper").actions), (300, 4))
    rngs = [np.random.default_rng(k) for k in range(4)]
    w.reset_slots(np.arange(4), rngs)
    free, every = hashlib.sha256(), hashlib.sha256()
    contact = False
    for a in actions:
        r = w.step(a)
        contact |= bool(r.terminated.any())  # a contact ends the episode (or stops the robot at a sphere)
        for h in ((every,) if contact else (free, every)):
            h.update(w.pose.tobytes())
            h.update(r.obs.tobytes())
        done = np.flatnonzero(r.terminated | r.truncated)
        if len(done):
            w.reset_slots(done, [rngs[k] for k in done])
    out["physx_free"] = free.hexdigest()[:16]
    out["physx_contact"] = every.hexdigest()[:16]
    return out
