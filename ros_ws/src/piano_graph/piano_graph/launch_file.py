"""Launch files in ROS 2's YAML format, resolved into the node processes they start.

A file that this module reads also runs unchanged under a real ``ros2 launch`` (launch_yaml):
it supports this subset of the format, with launch_yaml's meaning.

- A top-level ``launch:`` list of entities, each a one-key mapping.
- ``arg`` (name, default, description): a launch argument, given as ``name:=value``; one
  without a default is required.
- ``let`` (name, value): sets a launch configuration.
- ``node`` (pkg, exec, name, namespace, args, output, param: [{name, value}],
  remap: [{from, to}]). ``args`` is split into words as launch splits it: the literal text
  as a shell would, a substitution's value never. ``output`` is accepted; the launch stand-in
  prints every node's output anyway.
- ``group`` (scoped, children), and ``push_ros_namespace`` / ``push-ros-namespace``
  (namespace), which a scoped group pops at its end.
- ``if`` / ``unless`` on any entity: after substitution, one of true, false, 1 or 0.
- The substitutions ``$(var NAME)`` and ``$(eval EXPRESSION)`` (Python, with the names of the
  math module), quoted and escaped as launch's grammar has them.

Attribute values are YAML strings, except ``scoped`` (a boolean) and a parameter's value (any
scalar or list of scalars). Anything else (another entity, substitution or attribute,
parameter files, nested parameters) is refused with an error naming it, never ignored.
Unlike ``ros2 launch``, an argument the file does not declare is refused too.
"""

import dataclasses
import math
import os
import re
import shlex
from collections.abc import Mapping
from pathlib import Path

import yaml

CONDITIONS = ("if", "unless")
ATTRIBUTES = {
    "arg": {"name", "default", "description"},
    "let": {"name", "value"},
    "node": {"pkg", "exec", "name", "namespace", "args", "output", "param", "remap"},
    "group": {"scoped", "children"},
    "push_ros_namespace": {"namespace"},
    "push-ros-namespace": {"namespace"},
}
ROS_NAMESPACE = "ros_namespace"  # the launch configuration launch_ros keeps the namespace in
_IDENTIFIER = re.compile(r"[A-Za-z][A-Za-z0-9_-]*")
_NODE_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_NAMESPACE = re.compile(r"/|(/[A-Za-z_][A-Za-z0-9_]*)+")


class LaunchFileError(ValueError):
    """A launch file, or the arguments given to it, cannot be resolved; says why."""


@dataclasses.dataclass(frozen=True)
class Argument:
    """A launch argument the file declares."""

    name: str
    default: str | None
    """The default as written (substitutions unresolved); None: the argument is required."""
    description: str


@dataclasses.dataclass(frozen=True)
class NodeProcess:
    """One node (or other executable of a package) that a launch file starts."""

    package: str
    executable: str
    name: str | None = None
    """The node name it is given (``-r __node:=``); None keeps the node's own."""
    namespace: str | None = None
    """Its absolute namespace (``-r __ns:=``); None keeps the node's own."""
    arguments: tuple[str, ...] = ()
    """Its command-line arguments before ``--ros-args``."""
    parameters: tuple[tuple[str, str], ...] = ()
    """(name, value) pairs; each value as ``-p name:=value`` parses it (YAML)."""
    remaps: tuple[tuple[str, str], ...] = ()

    @property
    def label(self) -> str:
        """What output and messages call it: its node name, else its executable."""
        return self.name or self.executable

    def ros_arguments(self) -> list[str]:
        """``--ros-args`` and its rules; empty when there are none."""
        rules = []
        if self.name is not None:
            rules += ["-r", f"__node:={self.name}"]
        if self.namespace is not None:
            rules += ["-r", f"__ns:={self.namespace}"]
        for name, value in self.parameters:
            rules += ["-p", f"{name}:={value}"]
        for source, target in self.remaps:
            rules += ["-r", f"{source}:={target}"]
        return ["--ros-args", *rules] if rules else []

    def command(self) -> list[str]:
        """The ``ros2 run`` command line that starts it."""
        return ["ros2", "run", self.package, self.executable, *self.arguments,
                *self.ros_arguments()]  # fmt: skip


def find_launch_file(package: str, file_name: str) -> Path:
    """``share/PACKAGE/launch/FILE_NAME`` of an installed package.

    Raises:
        LaunchFileError: if the package is not installed or has no such launch file.
    """
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

    try:
        launch_dir = Path(get_package_share_directory(package)) / "launch"
    except PackageNotFoundError:
        raise LaunchFileError(
            f"package '{package}' not found (is the workspace sourced?)"
        ) from None
    path = launch_dir / file_name
    if not path.is_file():
        found = (
            sorted(p.name for p in launch_dir.glob("*.launch.*")) if launch_dir.is_dir() else []
        )
        raise LaunchFileError(
            f"package '{package}' has no launch file '{file_name}' "
            f"(it has: {', '.join(found) or 'none'})"
        )
    return path


def executable_path(package: str, executable: str) -> Path | None:
    """The installed executable ``ros2 run PACKAGE EXECUTABLE`` would start; None if there is
    none."""
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix

    try:
        path = Path(get_package_prefix(package)) / "lib" / package / executable
    except PackageNotFoundError:
        return None
    return path if path.is_file() and os.access(path, os.X_OK) else None


def parse_launch_arguments(words: list[str]) -> dict[str, str]:
    """``name:=value`` words as a dict.

    Raises:
        LaunchFileError: if a word is not ``name:=value``.
    """
    arguments = {}
    for word in words:
        name, separator, value = word.partition(":=")
        if not separator or not name:
            raise LaunchFileError(f"launch arguments are NAME:=VALUE, not '{word}'")
        arguments[name] = value
    return arguments


def declared_arguments(path: Path) -> list[Argument]:
    """The launch arguments the file declares, in its order, conditional ones included."""
    path = Path(path)
    found = []

    def walk(entities):
        for entity in entities:
            kind, attributes = _entity(path, entity)
            if kind == "arg":
                name = _string(path, kind, "name", attributes)
                default = attributes.get("default")
                if default is not None:
                    default = _string(path, kind, "default", attributes)
                description = attributes.get("description", "no description given")
                found.append(Argument(name, default, description))
            elif kind == "group":
                walk(_children(path, attributes))

    walk(_read(path))
    return found


def load(path: Path, arguments: Mapping[str, str] | None = None) -> list[NodeProcess]:
    """The processes the launch file starts with these launch arguments, in its order.

    Raises:
        LaunchFileError: for a file this module cannot resolve, an argument it does not
            declare, a required argument not given, a substitution that fails.
    """
    path = Path(path)
    arguments = dict(arguments or {})
    declared = {argument.name for argument in declared_arguments(path)}
    unknown = sorted(set(arguments) - declared)
    if unknown:
        raise LaunchFileError(
            f"{path.name} has no launch argument {', '.join(map(repr, unknown))} "
            f"(its arguments: {', '.join(sorted(declared)) or 'none'})"
        )
    resolver = _Resolver(path, arguments)
    resolver.visit_all(_read(path))
    return resolver.nodes


# ------------------------------------------------------------------------------ file structure


def _read(path: Path) -> list:
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as error:
        raise LaunchFileError(f"cannot read {path}: {error.strerror}") from None
    except yaml.YAMLError as error:
        raise LaunchFileError(f"{path.name} is not valid YAML: {error}") from None
    if (
        not isinstance(data, dict)
        or list(data) != ["launch"]
        or not isinstance(data["launch"], list)
    ):
        raise LaunchFileError(f"{path.name}: expected one top-level 'launch:' list")
    return data["launch"]


def _entity(path: Path, entity) -> tuple[str, dict]:
    """(kind, attributes) of a list item, its attributes checked against the kind's."""
    if not isinstance(entity, dict) or len(entity) != 1:
        raise LaunchFileError(f"{path.name}: an entity is a one-key mapping, not {entity!r}")
    [(kind, attributes)] = entity.items()
    if kind not in ATTRIBUTES:
        raise LaunchFileError(
            f"{path.name}: unsupported entity '{kind}' (supported: {', '.join(ATTRIBUTES)})"
        )
    if not isinstance(attributes, dict):
        raise LaunchFileError(f"{path.name}: '{kind}' needs attributes, not {attributes!r}")
    unexpected = sorted(set(attributes) - ATTRIBUTES[kind] - set(CONDITIONS))
    if unexpected:
        raise LaunchFileError(
            f"{path.name}: unsupported attribute(s) of '{kind}': {', '.join(unexpected)}"
        )
    return kind, attributes


def _string(path: Path, kind: str, key: str, attributes: dict) -> str:
    if key not in attributes:
        raise LaunchFileError(f"{path.name}: '{kind}' needs '{key}'")
    value = attributes[key]
    if not isinstance(value, str):
        # launch_yaml checks types without coercing them: `default: 0` fails there too
        raise LaunchFileError(
            f'{path.name}: {kind} {key} must be a string; quote it: {key}: "{value}"'
        )
    return value


def _children(path: Path, attributes: dict) -> list:
    children = attributes.get("children")
    if not isinstance(children, list):
        raise LaunchFileError(f"{path.name}: a group needs a 'children' list")
    return children


# ------------------------------------------------------------------------------ substitutions


@dataclasses.dataclass(frozen=True)
class _Substitution:
    name: str
    arguments: tuple[tuple, ...]  # each argument: a tuple of fragments


class _TemplateParser:
    """Splits a value into fragments: literal text (escapes applied) and substitutions."""

    def __init__(self, text: str):
        self.text = text
        self.position = 0

    def template(self) -> tuple:
        return self.fragments(stop="")

    def fragments(self, stop: str) -> tuple:
        """Fragments up to the end or a character of ``stop`` (not consumed)."""
        fragments, literal = [], []
        while self.position < len(self.text) and self.text[self.position] not in stop:
            if self.text[self.position] == "\\" and self.position + 1 < len(self.text):
                literal.append(self.text[self.position + 1])
                self.position += 2
            elif self.text.startswith("$(", self.position):
                if literal:
                    fragments.append("".join(literal))
                    literal = []
                fragments.append(self.substitution())
            else:
                literal.append(self.text[self.position])
                self.position += 1
        if literal:
            fragments.append("".join(literal))
        return tuple(fragments)

    def substitution(self) -> _Substitution:
        start = self.position
        match = _IDENTIFIER.match(self.text, self.position + 2)
        if not match:
            raise self.error("a substitution name after '$('", start)
        self.position = match.end()
        arguments = []
        while self.position < len(self.text) and self.text[self.position] == " ":
            self.position += 1
            arguments.append(self.argument())
        if self.position >= len(self.text) or self.text[self.position] != ")":
            raise self.error("')' closing the substitution", start)
        self.position += 1
        return _Substitution(match.group(), tuple(arguments))

    def argument(self) -> tuple:
        quote = self.text[self.position : self.position + 1]
        if quote in ("'", '"'):
            start = self.position
            self.position += 1
            value = self.fragments(stop=quote)
            if self.position >= len(self.text):
                raise self.error(f"the closing {quote}", start)
            self.position += 1
            return value
        value = self.fragments(stop=" ()'\"")
        if not value:
            raise self.error("a substitution argument", self.position)
        return value

    def error(self, expected: str, start: int) -> LaunchFileError:
        return LaunchFileError(f"expected {expected} in {self.text!r} (from column {start + 1})")


class _Resolver:
    """Visits the entities in order, as launch does, collecting the nodes to start."""

    def __init__(self, path: Path, arguments: dict[str, str]):
        self.path = path
        self.configurations = dict(arguments)
        self.nodes: list[NodeProcess] = []

    def fail(self, message: str) -> LaunchFileError:
        return LaunchFileError(f"{self.path.name}: {message}")

    def visit_all(self, entities: list) -> None:
        for entity in entities:
            kind, attributes = _entity(self.path, entity)
            if self.condition_holds(kind, attributes):
                getattr(self, "visit_" + kind.replace("-", "_"))(attributes)

    def condition_holds(self, kind: str, attributes: dict) -> bool:
        if all(key in attributes for key in CONDITIONS):
            raise self.fail(f"'{kind}' has both 'if' and 'unless'")
        for key in CONDITIONS:
            if key in attributes:
                value = self.resolve(kind, key, attributes).lower()
                if value not in ("true", "false", "1", "0"):
                    raise self.fail(f"{kind} {key}: {value!r} is not true, false, 1 or 0")
                return (value in ("true", "1")) == (key == "if")
        return True

    def resolve(self, kind: str, key: str, attributes: dict) -> str:
        """An attribute's string with its substitutions performed."""
        return self.perform(self.parse(_string(self.path, kind, key, attributes)))

    def parse(self, text: str) -> tuple:
        try:
            return _TemplateParser(text).template()
        except LaunchFileError as error:
            raise self.fail(str(error)) from None

    def perform(self, fragments: tuple) -> str:
        return "".join(self.substitute(f) if isinstance(f, _Substitution) else f
                       for f in fragments)  # fmt: skip

    def substitute(self, substitution: _Substitution) -> str:
        values = [self.perform(argument) for argument in substitution.arguments]
        written = f"$({' '.join([substitution.name, *values])})"
        if substitution.name not in ("var", "eval"):
            raise self.fail(f"unsupported substitution {written} (supported: var, eval)")
        if len(values) != 1:
            raise self.fail(f"{written} takes one argument, not {len(values)}")
        if substitution.name == "var":
            if values[0] not in self.configurations:
                raise self.fail(f"{written}: no launch argument or let named '{values[0]}'")
            return self.configurations[values[0]]
        try:
            # As launch's PythonExpression: the math module's names, and math itself.
            return str(eval(values[0], {}, {**vars(math), "math": math}))  # noqa: S307
        except Exception as error:
            raise self.fail(f"{written} failed: {type(error).__name__}: {error}") from None

    def command_line(self, text: str) -> tuple[str, ...]:
        """Words of a command line, as launch splits them: the literal text as a shell would,
        while a substitution's value extends the word it is in."""
        words, word, pending = [], "", False
        for fragment in self.parse(text):
            if isinstance(fragment, _Substitution):
                word, pending = word + self.substitute(fragment), True
                continue
            try:
                tokens = shlex.split(fragment)
            except ValueError as error:
                raise self.fail(f"args {text!r}: {error}") from None
            if pending and (not tokens or fragment[0].isspace()):
                words.append(word)
                word, pending = "", False
            if not tokens:
                continue
            word, pending = word + tokens[0], True
            if len(tokens) > 1:
                words += [word, *tokens[1:-1]]
                word = tokens[-1]
            if fragment[-1].isspace():
                words.append(word)
                word, pending = "", False
        if pending:
            words.append(word)
        return tuple(words)

    def visit_arg(self, attributes: dict) -> None:
        name = _string(self.path, "arg", "name", attributes)
        if name not in self.configurations:
            if "default" not in attributes:
                description = attributes.get("description", "no description given")
                raise self.fail(
                    f"required launch argument '{name}' ({description}) was not given: "
                    f"pass {name}:=VALUE"
                )
            self.configurations[name] = self.resolve("arg", "default", attributes)

    def visit_let(self, attributes: dict) -> None:
        name = self.resolve("let", "name", attributes)
        self.configurations[name] = self.resolve("let", "value", attributes)

    def visit_group(self, attributes: dict) -> None:
        scoped = attributes.get("scoped", True)
        if not isinstance(scoped, bool):
            raise self.fail(f"group scoped must be true or false, not {scoped!r}")
        children = _children(self.path, attributes)
        saved = dict(self.configurations)
        self.visit_all(children)
        if scoped:
            self.configurations = saved

    def visit_push_ros_namespace(self, attributes: dict) -> None:
        pushed = self.resolve("push_ros_namespace", "namespace", attributes)
        namespace = _absolute(_prefix(self.configurations.get(ROS_NAMESPACE), pushed))
        self.configurations[ROS_NAMESPACE] = self.valid_namespace(namespace)

    def valid_namespace(self, namespace: str) -> str:
        if not _NAMESPACE.fullmatch(namespace):
            raise self.fail(
                f"namespace {namespace!r} is invalid: '/', then names of letters, digits and _ "
                "joined by '/', none starting with a digit"
            )
        return namespace

    def visit_node(self, attributes: dict) -> None:
        package = self.resolve("node", "pkg", attributes)
        executable = self.resolve("node", "exec", attributes)
        name = self.resolve("node", "name", attributes) if "name" in attributes else None
        if name is not None and not _NODE_NAME.fullmatch(name):
            raise self.fail(f"node name {name!r} is invalid: letters, digits and _ only")
        own = self.resolve("node", "namespace", attributes) if "namespace" in attributes else None
        namespace = _absolute(_prefix(self.configurations.get(ROS_NAMESPACE), own))
        arguments = ()
        if "args" in attributes:
            arguments = self.command_line(_string(self.path, "node", "args", attributes))
        self.nodes.append(
            NodeProcess(
                package=package,
                executable=executable,
                name=name,
                namespace=None if namespace is None else self.valid_namespace(namespace),
                arguments=arguments,
                parameters=tuple(self.parameters(attributes.get("param", []))),
                remaps=tuple(self.remaps(attributes.get("remap", []))),
            )
        )

    def parameters(self, entries) -> list[tuple[str, str]]:
        if not isinstance(entries, list):
            raise self.fail("node param must be a list of {name, value}")
        found = []
        for entry in entries:
            if not isinstance(entry, dict) or set(entry) != {"name", "value"}:
                raise self.fail(
                    f"node param entries are {{name, value}} (no parameter files or nested "
                    f"parameters), not {entry!r}"
                )
            found.append((self.resolve("param", "name", entry), self.parameter(entry["value"])))
        return found

    def parameter(self, value) -> str:
        """A parameter's value as ``-p name:=VALUE`` reads it (YAML)."""
        if isinstance(value, str):
            text = self.perform(self.parse(value))
            return text if text else "''"  # rcl refuses an empty override
        if isinstance(value, list) and all(isinstance(v, str) for v in value):
            value = [self.perform(self.parse(v)) for v in value]
        if isinstance(value, (bool, int, float, list)):
            return yaml.safe_dump(value, default_flow_style=True).removesuffix("\n...\n").strip()
        raise self.fail(f"a parameter value is a scalar or a list, not {value!r}")

    def remaps(self, entries) -> list[tuple[str, str]]:
        if not isinstance(entries, list):
            raise self.fail("node remap must be a list of {from, to}")
        found = []
        for entry in entries:
            if not isinstance(entry, dict) or set(entry) != {"from", "to"}:
                raise self.fail(f"node remap entries are {{from, to}}, not {entry!r}")
            found.append(
                (self.resolve("remap", "from", entry), self.resolve("remap", "to", entry))
            )
        return found


def _prefix(base: str | None, namespace: str | None) -> str | None:
    """``namespace`` under ``base`` unless it is absolute (launch_ros's prefix_namespace)."""
    if base in (None, "", "/") or (namespace is not None and namespace.startswith("/")):
        return namespace if namespace is not None else base
    return base if namespace is None else base.rstrip("/") + "/" + namespace


def _absolute(namespace: str | None) -> str | None:
    if namespace is None or namespace.startswith("/"):
        return namespace
    return "/" + namespace
