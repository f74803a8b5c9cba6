"""Command-line handling of record and play that needs no running graph."""

import argparse

import pytest

from piano_eval import info_cli, play, record


def test_default_selection_is_clock_and_the_piano_namespace():
    wants = record.topic_filter([], record_all=False, namespace="/piano")
    assert wants("/clock") and wants("/piano/keyboard") and wants("/piano/sub/topic")
    assert not wants("/pianola") and not wants("/rosout") and not wants("/other/piano")


def test_explicit_topics_and_all():
    wants = record.topic_filter(["piano/goal", "/clock"], record_all=True, namespace="/piano")
    assert wants("/piano/goal") and wants("/clock") and not wants("/piano/keyboard")
    assert record.topic_filter([], record_all=True, namespace="/piano")("/rosout")


def test_metadata_flags_are_key_value_pairs():
    assert record.parse_metadata(["piece=twinkle", "note=a=b", "empty="]) == {
        "piece": "twinkle",
        "note": "a=b",
        "empty": "",
    }
    with pytest.raises(ValueError, match="not KEY=VALUE"):
        record.parse_metadata(["seed"])


def test_record_refuses_bad_metadata_and_existing_output(tmp_path, capsys):
    assert record.main(["-o", str(tmp_path / "a"), "--metadata", "=3"]) == 1
    assert not (tmp_path / "a").exists()
    assert record.main(["-o", str(tmp_path)]) == 1
    assert "already exists" in capsys.readouterr().err


def test_play_rejects_a_non_positive_rate(capsys):
    with pytest.raises(SystemExit):
        play.build_parser().parse_args(["bag", "--rate", "0"])
    assert "must be positive" in capsys.readouterr().err


@pytest.mark.parametrize(
    "argv",
    [
        ["-o", "out", "-a"],
        ["-o", "out", "/piano/goal", "/piano/keyboard"],
        ["/piano/goal", "-o", "out", "/piano/keyboard"],
        ["/piano/goal", "/piano/keyboard", "-o", "out"],
    ],
)
def test_record_takes_options_before_between_and_after_the_topics(argv):
    args = record.parse_args(argv)
    assert args.output == "out"
    assert args.topics == [arg for arg in argv if arg.startswith("/")]
    assert args.all == ("-a" in argv)


def test_record_refuses_an_option_after_a_double_dash(capsys):
    with pytest.raises(SystemExit) as refused:
        record.parse_args(["--", "-o", "X"])
    assert refused.value.code == 2
    assert "options may not follow '--' (got '-o')" in capsys.readouterr().err
    assert record.parse_args(["/piano/goal", "--", "/piano/keyboard"]).topics == [
        "/piano/goal",
        "/piano/keyboard",
    ]


def test_the_bag_commands_give_their_arguments_to_a_parser_of_the_ros2_stand_in():
    given = {module: argparse.ArgumentParser() for module in (record, play, info_cli)}
    for module, parser in given.items():
        assert module.build_parser(parser) is parser
    assert given[record].parse_intermixed_args(["/piano/goal", "-o", "out"]).output == "out"
    assert given[play].parse_args(["--rate", "2", "bag"]).rate == 2.0
    assert given[info_cli].parse_args(["bag"]).bag == "bag"
