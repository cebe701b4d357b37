"""``make demo``: one full sim episode as separate processes on one LCM bus.

sim bridge (lockstep, head camera) -> perception (one image -> task label) -> retrieval (label ->
gain set) -> controller (lockstep, 50 Hz of sim time) -> sim bridge, with the episode operator
(:mod:`launcher.episode`) as the ``main`` process that starts the task and prints the summary.

    python -m launcher.demo [--scene follow_surface] [--seed 0] [--backend simcnn|oracle|molmo|local:PATH] [--record RUN.rrd]

``--record`` (``make demo VIEW=1``) adds the live recorder (:mod:`launcher.record`), a process that
listens to the bus and writes the episode as a Rerun recording while it runs.

The default perception backend is ``simcnn``: the committed CNN (trained on simulator renders
only) answers the question tree from the head-camera image, on the CPU. ``--backend oracle``
reads the simulator's ground truth instead (flagged as such everywhere); ``--backend molmo``
needs a CUDA GPU and the Molmo-7B-O 4-bit weights (see the README).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from launcher.spec import ProcessSpec, StackSpec
from launcher.supervisor import run_stack

__all__ = ["demo_stack"]


def demo_stack(scene: str, seed: int, backend: str, *, json_out: Path | None = None, progress: bool = True,
               python: str = sys.executable, record: Path | None = None,
               controller_config: Path | None = None) -> StackSpec:
    """The processes of one episode, in start order (with ``record``: the live recorder first, writing that .rrd;
    with ``controller_config``: the controller reads that config file)."""
    controller = (python, "-m", "rt_controller", "--lockstep",
                  *(("--config", str(controller_config)) if controller_config is not None else ()))
    episode = [python, "-m", "launcher.episode", "--scene", scene]
    if json_out is not None:
        episode += ["--json-out", str(json_out)]
    if not progress:
        episode.append("--no-progress")
    recorder = () if record is None else (
        ProcessSpec(name="recorder", argv=(python, "-m", "launcher.record", "--out", str(record)),
                    ready_line="recorder: listening"),)
    return StackSpec(processes=(
        *recorder,
        ProcessSpec(name="controller", argv=controller),
        # Each process below starts once the one before it has subscribed (ready_line), so no
        # one-shot message (the label, the gain set) is published before its subscriber exists.
        ProcessSpec(name="retrieval", argv=(python, "-m", "retrieval", "serve"), ready_line="ready: subscribed"),
        ProcessSpec(name="episode", argv=tuple(episode), main=True, ready_line="episode: listening"),
        ProcessSpec(name="perception", argv=(python, "-m", "perception", "serve", "--backend", backend, "--once"),
                    oneshot=True, ready_line="READY", ready_timeout_s=600.0),
        # The sim starts last: its first camera frame and state find every subscriber up.
        ProcessSpec(name="sim", argv=(python, "-m", "sim_bridge", "--scene", scene, "--seed", str(seed),
                                      "--lockstep", "--camera-hz", "1")),
    ), grace_s=3.0)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m launcher.demo", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scene", default="follow_surface", help="sim scene = task (python -m sim_bridge list)")
    parser.add_argument("--seed", type=int, default=0, help="scene variation seed")
    parser.add_argument("--backend", default="simcnn",
                        help="perception backend: simcnn[:WEIGHTS] | oracle | molmo[:DIR] | local:DIR")
    parser.add_argument("--json-out", type=Path, help="write the episode result as JSON")
    parser.add_argument("--no-progress", action="store_true")
    parser.add_argument("--record", type=Path, metavar="RRD", help="record the episode live as a Rerun recording (.rrd)")
    args = parser.parse_args(argv)
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    os.environ.setdefault("MUJOCO_GL", "egl")
    return run_stack(demo_stack(args.scene, args.seed, args.backend, json_out=args.json_out, progress=not args.no_progress,
                                record=args.record))


if __name__ == "__main__":
    raise SystemExit(main())
