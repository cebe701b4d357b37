"""The bridge's command line: options reach the config; bad values stop it before any I/O."""

from __future__ import annotations

import pytest

from hw_bridge.__main__ import _options, build_parser, main


def test_help_and_defaults() -> None:
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    args = build_parser().parse_args(["--network-interface", "eth0"])
    assert args.domain_id == 0 and not args.dry_run and args.speed_scale == 1.0 and args.can_interface is None


def test_help_lists_the_gripper_backends(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "--gripper {dex1,can,none}" in text and "Default: dex1, or can when --can-interface is given" in text
    assert build_parser().parse_args(["--network-interface", "eth0"]).gripper is None  # = dex1 (a stock G1)
    assert build_parser().parse_args(["--network-interface", "eth0", "--gripper", "none"]).gripper == "none"


def test_contradictory_gripper_options_are_refused_before_any_io() -> None:
    assert main(["--network-interface", "lo", "--gripper", "dex1", "--can-interface", "virtual"]) == 4
    assert main(["--network-interface", "lo", "--gripper", "can"]) == 4  # CAN without an interface
    assert main(["--network-interface", "lo", "--dex1-stroke-m", "0"]) == 4  # a bad Dex1 mapping


def test_bad_speed_scale_or_can_layout_is_refused_before_any_io() -> None:
    assert main(["--network-interface", "lo", "--speed-scale", "2"]) == 4
    assert main(["--network-interface", "lo", "--can-interface", "virtual", "--can-channel", "x",
                 "--can-cmd-ids", "0x201", "0x201"]) == 4


def test_can_options_are_json_values() -> None:
    assert _options(["port=43113", "fd=false", "name=can0"]) == {"port": 43113, "fd": False, "name": "can0"}
