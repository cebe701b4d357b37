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


def test_bad_speed_scale_or_can_layout_is_refused_before_any_io() -> None:
    assert main(["--network-interface", "lo", "--speed-scale", "2"]) == 4
    assert main(["--network-interface", "lo", "--can-interface", "virtual", "--can-channel", "x",
                 "--can-cmd-ids", "0x201", "0x201"]) == 4


def test_can_options_are_json_values() -> None:
    assert _options(["port=43113", "fd=false", "name=can0"]) == {"port": 43113, "fd": False, "name": "can0"}
