"""Config dataclasses as ROS parameters: their names, defaults and one-line descriptions.

Every node keeps its options in config dataclasses whose fields carry attribute docstrings;
``ros_graph.declare_config`` declares one parameter per field, and the same fields make the
node's ``--help``. Free of rclpy, so that ``--help`` answers without starting ROS.
"""

import ast
import dataclasses
import inspect
import textwrap
from collections.abc import Iterable, Sequence


@dataclasses.dataclass(frozen=True)
class ParameterDoc:
    """One parameter of a node as its ``--help`` lists it."""

    name: str
    default: object
    description: str


def field_docs(cls: type) -> dict[str, str]:
    """The attribute docstrings of a dataclass: the string literal after each field."""
    try:
        tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    except (OSError, TypeError):  # source not shipped: the names and defaults still show
        return {}
    body = tree.body[0].body
    docs = {}
    for node, following in zip(body, body[1:]):
        if (
            isinstance(node, ast.AnnAssign)
            and isinstance(node.target, ast.Name)
            and isinstance(following, ast.Expr)
            and isinstance(following.value, ast.Constant)
            and isinstance(following.value.value, str)
        ):
            docs[node.target.id] = " ".join(following.value.value.split())
    return docs


def config_parameters(
    config, prefix: str = "", only: Sequence[str] | None = None
) -> list[ParameterDoc]:
    """The parameters ``declare_config(node, config, prefix)`` declares (``only``: a subset)."""
    docs = field_docs(type(config))
    return [
        ParameterDoc(prefix + field.name, getattr(config, field.name), docs.get(field.name, ""))
        for field in dataclasses.fields(config)
        if only is None or field.name in only
    ]


def wants_help(argv: Sequence[str]) -> bool:
    """Whether a node's command line asks for ``--help`` (before any ``--ros-args``)."""
    own = list(argv[1:])
    if "--ros-args" in own:
        own = own[: own.index("--ros-args")]
    return "-h" in own or "--help" in own


def help_text(name: str, summary: str, parameters: Iterable[ParameterDoc]) -> str:
    """A node's ``--help``: how to start it, then each parameter with its default."""
    lines = [
        f"usage: ros2 run PKG {name} [--ros-args -p NAME:=VALUE ...]",
        "",
        summary.strip(),
        "",
        "parameters (-p NAME:=VALUE; ros2 param set NODE NAME VALUE):",
    ]
    parameters = list(parameters)
    width = max((len(p.name) for p in parameters), default=0)
    for parameter in parameters:
        default = "(unset)" if parameter.default is None else repr(parameter.default)
        described = " ".join(filter(None, (parameter.description, f"[default: {default}]")))
        lines.append(f"  {parameter.name:<{width}}  {described}")
    return "\n".join(lines) + "\n"
