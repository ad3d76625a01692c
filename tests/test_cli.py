import pytest

from ssl_blackout_env.cli import GROUPS, build_parser, main


def test_help_lists_groups(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    for name in GROUPS:
        assert name in out


def test_no_command_prints_help_and_fails(capsys):
    assert main([]) == 2
    assert "usage" in capsys.readouterr().out


def test_group_without_subcommand_fails(capsys):
    for group in GROUPS:
        assert main([group]) == 2


def test_parser_builds():
    assert build_parser().prog == "ssl-blackout"
