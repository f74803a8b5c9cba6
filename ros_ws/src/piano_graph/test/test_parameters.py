"""Config dataclasses as parameters: the docs, defaults and --help a node prints."""

import dataclasses

from piano_graph.parameters import (
    ParameterDoc,
    config_parameters,
    field_docs,
    help_text,
    wants_help,
)


@dataclasses.dataclass(frozen=True)
class _Options:
    rate: float = 20.0
    """Steps per second,
    wrapped over two lines."""
    name: str = "twinkle"
    undocumented: int = 3


def test_field_docs_are_the_literals_after_each_field_joined_on_one_line():
    assert field_docs(_Options) == {"rate": "Steps per second, wrapped over two lines."}


def test_config_parameters_take_the_instances_values_a_prefix_and_a_subset():
    parameters = config_parameters(_Options(rate=5.0), prefix="search.")
    assert parameters == [
        ParameterDoc("search.rate", 5.0, "Steps per second, wrapped over two lines."),
        ParameterDoc("search.name", "twinkle", ""),
        ParameterDoc("search.undocumented", 3, ""),
    ]
    assert [p.name for p in config_parameters(_Options(), only=("name",))] == ["name"]


def test_help_is_asked_only_before_the_ros_arguments():
    assert wants_help(["node", "--help"])
    assert wants_help(["node", "-h", "--ros-args", "-p", "x:=1"])
    assert not wants_help(["node", "--ros-args", "-p", "help:=--help"])
    assert not wants_help(["node"])


def test_help_text_lists_every_parameter_with_its_default():
    text = help_text("sim_node", "Steps the piano.", config_parameters(_Options()))
    lines = text.splitlines()
    assert lines[0].startswith("usage: ros2 run PKG sim_node")
    assert "Steps the piano." in lines
    assert "  rate          Steps per second, wrapped over two lines. [default: 20.0]" in lines
    assert "  name          [default: 'twinkle']" in lines
