"""The `fcservice` command line: every subcommand is listed without being imported, and is
configured and run from its module when named."""

import importlib

import pytest

from fcservice.cli import SUBCOMMANDS, build_parser, chosen_command, main


@pytest.mark.parametrize("command", sorted(SUBCOMMANDS))
def test_every_subcommand_has_its_options_and_a_run_in_its_module(command, capsys):
    module = importlib.import_module(SUBCOMMANDS[command][0])
    assert callable(module.run)
    with pytest.raises(SystemExit) as done:
        main([command, "--help"])
    assert done.value.code == 0
    assert capsys.readouterr().out.startswith(f"usage: fcservice {command}")


def test_the_command_is_the_first_word_that_is_not_an_option():
    assert chosen_command(["sim", "--law", "bc"]) == "sim"
    assert chosen_command(["-h", "report", "x"]) == "report"
    assert chosen_command(["--help"]) is None
    assert chosen_command(["nosuch", "sim"]) is None


def test_only_the_named_command_has_its_options(capsys: pytest.CaptureFixture[str]) -> None:
    assert build_parser("bench").parse_args(["bench", "--quick"]).quick
    with pytest.raises(SystemExit):
        build_parser("sim").parse_args(["bench", "--quick"])  # bench's module was not imported
    assert "unrecognized arguments: --quick" in capsys.readouterr().err


def test_no_command_prints_the_list_and_exits_2_and_an_unknown_one_is_one_line(capsys):
    assert main([]) == 2
    listing = capsys.readouterr().out
    listed = {line.split()[0] for line in listing.splitlines() if line.startswith("    ") and line[4] != " "}
    assert listed == set(SUBCOMMANDS)  # a long name has its help on the next line, as argparse wraps it
    with pytest.raises(SystemExit) as done:
        main(["nosuch"])
    assert done.value.code == 2
    assert "invalid choice: 'nosuch'" in capsys.readouterr().err
