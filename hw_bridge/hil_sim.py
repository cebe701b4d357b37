"""``make hil-sim``: controller -> LCM -> hw_bridge -> DDS -> emulated G1, for one task of the paper.

Runs four things on one machine, each but the last in its own process, on a private LCM port, DDS
domain and CAN port:

1. the emulated G1 (``python -m hw_bridge.emulated_g1``: rt/lowstate, rt/arm_sdk, CAN grippers);
2. the hardware bridge (``python -m hw_bridge --network-interface lo``, default safety settings);
3. the controller (``python -m rt_controller``, real time at 50 Hz, its documented CLI);
4. this script as the operator: once the bridge is ACTIVE it publishes a gain set by hand for
   the paper's task (1) "follow an irregular surface" (paper Table 1: K_z = 3 virtual N/m,
   D_z = 2 virtual N s/m, here on all three axes) and a TASK_COMMAND START ``follow_surface``,
   then records CONTROLLER_STATUS until the task ends.

Exit 0 only if all of these hold:

* the task ran and ended on its own (RUNNING, then idle again) within its time budget;
* the right hand's tracking error e = x_ref - x stayed within the paper's bounds for this task
  (mean |e_z| <= 0.016 m, max |e_z| <= 0.024 m; the paper bounds only z, so x and y get 1.5x
  the max: |e| <= 0.036 m on every axis);
* no safety limit was hit: the bridge had no emergency, refused no command, clamped no joint
  limit, gain, feed-forward or slew, released nothing for staleness, and ended released normally;
  the controller reported no fault; the emulator saw no bad CRC, no leg command, no change of the
  waist hold and no joint past its range.

The emulated G1 has no table: the surface contact of the task is not simulated here (the MuJoCo
bridge's scenes do that); this run rehearses the hardware path.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["main"]

REPO = Path(__file__).resolve().parents[1]
TASK = "follow_surface"
# Paper Table 1, follow surface (R): mean |e_z| 0.016 m, max |e_z| 0.024 m; K_z 3, D_z 2.
BOUND_MEAN_EZ = 0.016  # [m]
BOUND_MAX_EZ = 0.024  # [m]
BOUND_MAX_E = 1.5 * BOUND_MAX_EZ  # [m] any axis: the paper bounds z only; x and y get 1.5x its max
K_TASK = (3.0, 3.0, 3.0)  # [virtual N/m]
D_TASK = (2.0, 2.0, 2.0)  # [virtual N s/m]
_RNG = random.SystemRandom()


def _start(name: str, args: list[str], out: Path) -> subprocess.Popen[bytes]:
    log = (out / f"{name}.log").open("wb")
    return subprocess.Popen([sys.executable, *args], cwd=REPO, stdout=log, stderr=subprocess.STDOUT, env=os.environ.copy())


def _wait_log(out: Path, name: str, text: str, timeout: float, proc: subprocess.Popen[bytes]) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if text in (out / f"{name}.log").read_text(errors="replace"):
            return
        if proc.poll() is not None:
            raise RuntimeError(f"{name} exited ({proc.returncode}) before logging {text!r}; see {out / (name + '.log')}")
        time.sleep(0.05)
    raise RuntimeError(f"{name} did not log {text!r} within {timeout:g} s; see {out / (name + '.log')}")


def _stop(proc: subprocess.Popen[bytes], timeout: float = 20.0) -> int:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    try:
        return proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        return proc.wait()


def _gain_set(seq: int) -> Any:
    from lcm_types import arm_gains_t, gain_set_t

    arm = arm_gains_t()
    arm.arm = arm_gains_t.ARM_RIGHT
    arm.K, arm.D = list(K_TASK), list(D_TASK)
    arm.gripper_id, arm.gripper_score = "", -1.0
    arm.gripper_open_rad, arm.gripper_close_rad = 0.0, 0.0
    msg = gain_set_t()
    msg.utime = int(time.time() * 1e6)
    msg.seq, msg.label_seq = seq, -1
    msg.query = msg.task_id = msg.trajectory = TASK
    msg.scenario_id = f"{TASK}/hil_sim"
    msg.task_score, msg.out_of_distribution, msg.is_default = 1.0, False, False
    msg.database_version = "hil_sim (paper Table 1, by hand)"
    msg.num_arms, msg.arms = 1, [arm]
    return msg


def _task_command(seq: int, gain_seq: int) -> Any:
    from lcm_types import task_command_t

    msg = task_command_t()
    msg.utime = int(time.time() * 1e6)
    msg.seq, msg.command, msg.trajectory, msg.gain_set_seq = seq, task_command_t.COMMAND_START, TASK, gain_seq
    return msg


def _operate(lc: Any, timeout_s: float) -> dict[str, Any]:
    """Publish the gain set and START; record the right hand's error while the task runs."""
    from lcm_types import channels
    from lcm_types.codec import decode, encode
    from lcm_types.joints import Arm

    seen: dict[str, Any] = {"started": False, "ended": False, "e": [], "fault_count": 0, "rejections": [],
                            "last_fault": "", "segments": []}

    def on_status(channel: str, data: bytes) -> None:
        st = decode(channel, data)
        seen["fault_count"] = st.fault_count
        seen["last_fault"] = st.last_fault_reason
        if st.last_rejection_reason and st.last_rejection_reason not in seen["rejections"]:
            seen["rejections"].append(st.last_rejection_reason)
        if st.task == TASK:
            seen["started"] = True
            if not seen["segments"] or seen["segments"][-1] != st.segment:
                seen["segments"].append(st.segment)
            for a in st.arms:
                if a.arm == int(Arm.RIGHT):
                    seen["e"].append(list(a.e))
        elif seen["started"]:
            seen["ended"] = True

    lc.subscribe(channels.CONTROLLER_STATUS, on_status)
    for _ in range(25):  # 0.5 s for the controller to settle on the bus
        lc.handle_timeout(20)
    lc.publish(channels.GAIN_SET, encode(channels.GAIN_SET, _gain_set(1)))
    for _ in range(10):
        lc.handle_timeout(20)
    lc.publish(channels.TASK_COMMAND, encode(channels.TASK_COMMAND, _task_command(1, 1)))
    end = time.monotonic() + timeout_s
    while not seen["ended"] and time.monotonic() < end:
        lc.handle_timeout(50)
    return seen


def _verdict(seen: dict[str, Any], bridge: dict[str, Any], emu: dict[str, Any], rc_bridge: int) -> list[str]:
    fails = []
    if not seen["started"]:
        fails.append(f"task {TASK!r} never started (controller rejections: {seen['rejections']})")
    elif not seen["ended"]:
        fails.append(f"task {TASK!r} did not end within its time budget (segments seen: {seen['segments']})")
    e = np.abs(np.array(seen["e"], dtype=float).reshape(-1, 3)) if seen["e"] else np.zeros((1, 3))
    if seen["started"]:
        if e[:, 2].mean() > BOUND_MEAN_EZ:
            fails.append(f"mean |e_z| {e[:, 2].mean():.4f} m > {BOUND_MEAN_EZ} m")
        if e[:, 2].max() > BOUND_MAX_EZ:
            fails.append(f"max |e_z| {e[:, 2].max():.4f} m > {BOUND_MAX_EZ} m")
        if e.max() > BOUND_MAX_E:
            fails.append(f"max |e| {e.max():.4f} m > {BOUND_MAX_E} m")
    if seen["fault_count"]:
        fails.append(f"controller faults: {seen['fault_count']} (last: {seen['last_fault']})")
    counters = bridge.get("counters", {})
    hits = {k: v for k, v in counters.items() if k != "sent" and v}
    if hits:
        fails.append(f"bridge safety limits hit: {hits} (last refusal: {bridge.get('last_refusal', '')!r})")
    if rc_bridge != 0 or bridge.get("exit") != "released":
        fails.append(f"bridge ended {bridge.get('exit')!r} (rc {rc_bridge}): {bridge.get('latched_reason', '')}")
    if bridge.get("lowstate_crc_bad") or bridge.get("contract_errors"):
        fails.append(f"bridge: {bridge.get('lowstate_crc_bad')} bad lowstate CRCs, {bridge.get('contract_errors')} bad messages")
    if emu.get("crc_bad") or emu.get("legs_touched") or emu.get("waist_changed"):
        fails.append(f"emulated G1: {emu.get('crc_bad')} bad command CRCs, {emu.get('legs_touched')} leg commands, "
                     f"{emu.get('waist_changed')} waist target changes")
    if emu.get("max_joint_limit_violation_rad", 0.0) > 0.0:
        fails.append(f"emulated G1: a joint went {emu['max_joint_limit_violation_rad']:.4f} rad past its range")
    return fails


def main(argv: list[str] | None = None) -> int:
    """Run the rehearsal; print the figures and the verdict; 0 = task within bounds and no safety limit hit."""
    p = argparse.ArgumentParser(prog="python -m hw_bridge.hil_sim", description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, help="folder for the logs and summaries (default: a temporary folder)")
    p.add_argument("--task-timeout-s", type=float, default=40.0)
    args = p.parse_args(argv)
    out = args.out or Path(tempfile.mkdtemp(prefix="hil_sim_"))
    out.mkdir(parents=True, exist_ok=True)
    os.environ.setdefault("LCM_DEFAULT_URL", f"udpm://239.255.76.67:{_RNG.randint(20000, 60000)}?ttl=0")
    domain, can_port = _RNG.randint(1, 230), _RNG.randint(20000, 60000)
    dds = ["--network-interface", "lo", "--domain-id", str(domain)]
    can = ["--can-interface", "udp_multicast", "--can-channel", "239.74.163.2", "--can-option", f"port={can_port}"]
    print(f"hil-sim: LCM {os.environ['LCM_DEFAULT_URL']}, DDS domain {domain} on lo, CAN udp_multicast port {can_port}; "
          f"logs in {out}", flush=True)
    from lcm_types.bus import open_lcm

    lc = open_lcm()
    procs: list[subprocess.Popen[bytes]] = []
    rc_bridge = -1
    seen: dict[str, Any] = {"started": False, "ended": False, "e": [], "fault_count": 0, "rejections": [], "segments": []}
    try:
        emu = _start("emulated_g1", ["-m", "hw_bridge.emulated_g1", *dds, *can, "--summary", str(out / "emulated_g1.json")], out)
        procs.append(emu)
        _wait_log(out, "emulated_g1", "emulated G1 up", 60, emu)
        bridge = _start("hw_bridge", ["-m", "hw_bridge", *dds, *can, "--summary", str(out / "hw_bridge.json"),
                                      "--record", str(out / "hw_bridge.jsonl")], out)
        procs.append(bridge)
        _wait_log(out, "hw_bridge", "rt/arm_sdk writer created", 60, bridge)
        ctrl = _start("rt_controller", ["-m", "rt_controller"], out)
        procs.append(ctrl)
        _wait_log(out, "hw_bridge", "RAMP_UP -> ACTIVE", 60, bridge)
        if ctrl.poll() is not None:
            raise RuntimeError(f"rt_controller exited ({ctrl.returncode}); see {out / 'rt_controller.log'}")
        seen = _operate(lc, args.task_timeout_s)
        # Bridge first: it ramps the arms down while the controller is still alive (stopping the
        # controller first would, correctly, show up as a stale-controller hold).
        rc_bridge = _stop(bridge)
        _stop(ctrl)
        _stop(emu)
    except RuntimeError as exc:
        print(f"hil-sim: FAILED to run: {exc}", flush=True)
        for proc in procs:
            _stop(proc, timeout=5)
        return 1
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.kill()
    bridge_sum = json.loads((out / "hw_bridge.json").read_text()) if (out / "hw_bridge.json").exists() else {}
    emu_sum = json.loads((out / "emulated_g1.json").read_text()) if (out / "emulated_g1.json").exists() else {}
    e = np.abs(np.array(seen["e"], dtype=float).reshape(-1, 3)) if seen["e"] else np.zeros((0, 3))
    if len(e):
        print(f"hil-sim: task {TASK}: {len(e)} ticks, segments {seen['segments']}; right hand |e| mean "
              f"{np.round(e.mean(axis=0), 4).tolist()} m, max {np.round(e.max(axis=0), 4).tolist()} m (x, y, z)")
    print(f"hil-sim: bridge {json.dumps({k: bridge_sum.get(k) for k in ('exit', 'counters', 'overruns', 'max_weight_step')})}")
    emu_keys = ("received", "crc_bad", "legs_touched", "waist_changed", "max_joint_limit_violation_rad")
    print(f"hil-sim: emulated G1 {json.dumps({k: emu_sum.get(k) for k in emu_keys})}")
    fails = _verdict(seen, bridge_sum, emu_sum, rc_bridge)
    for f in fails:
        print(f"hil-sim: FAIL: {f}")
    print("hil-sim: PASS" if not fails else f"hil-sim: FAILED ({len(fails)} checks); logs in {out}", flush=True)
    return 0 if not fails else 1


if __name__ == "__main__":
    sys.exit(main())
