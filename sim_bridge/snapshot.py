"""Save head-camera PNGs of scene variations (after a short settle)."""

from __future__ import annotations

from pathlib import Path

from PIL import Image

from g1_description.robot import CONTROL_PERIOD_S
from sim_bridge.camera import HeadCamera
from sim_bridge.sim import G1Sim

__all__ = ["save_snapshot"]


def save_snapshot(scene: str, seed: int, out_dir: Path, *, width: int = 640, height: int = 480, settle_s: float = 0.2) -> Path:
    """Render ``scene``/``seed`` from the head camera after ``settle_s`` [s] of start-pose hold; return the PNG path."""
    sim = G1Sim(scene, seed)
    for _ in range(round(settle_s / CONTROL_PERIOD_S)):
        sim.advance()
    cam = HeadCamera(sim.model, width, height)
    try:
        rgb = cam.render(sim.data)
    finally:
        cam.close()
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f"{scene}_seed{seed}.png"
    Image.fromarray(rgb).save(path)
    return path
