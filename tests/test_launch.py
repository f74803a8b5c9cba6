"""YAML launch files: resolved by piano_graph.launch_file, run by `ros2 launch` as real nodes."""

import json
import os
import re
import signal
import textwrap
import time
from pathlib import Path

import pytest
import yaml
from mcap.reader import make_reader

from piano_graph.launch_file import LaunchFileError, declared_arguments, load

PERFORMANCE = Path(__file__).resolve().parents[1] / (
    "ros_ws/src/piano_graph/launch/performance.launch.yaml"
)
TRAINING = PERFORMANCE.with_name("training.launch.yaml")
STARTED = re.compile(r"\[launch\] started (\S+) \(pid (\d+)\)")


def launch_file(tmp_path, text, name="test.launch.yaml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def only_node(path, arguments=None):
    [node] = load(path, arguments)
    return node


def test_arguments_take_their_defaults_unless_given_and_substitute_into_strings(tmp_path):
    path = launch_file(tmp_path, """\
        launch:
        - arg: {name: piece, default: twinkle, description: what to play}
        - arg: {name: seed, default: "0"}
        - arg: {name: take, default: "$(var piece)-$(var seed)"}
        - let: {name: label, value: "take $(var take)"}
        - node:
            pkg: piano_score
            exec: score_node
            param:
            - {name: piece, value: $(var piece)}
            - {name: label, value: $(var label)}
        """)  # fmt: skip
    assert [(a.name, a.default, a.description) for a in declared_arguments(path)] == [
        ("piece", "twinkle", "what to play"),
        ("seed", "0", "no description given"),
        ("take", "$(var piece)-$(var seed)", "no description given"),
    ]
    assert only_node(path).parameters == (("piece", "twinkle"), ("label", "take twinkle-0"))
    given = only_node(path, {"piece": "fur_elise", "seed": "3"})
    assert given.parameters == (("piece", "fur_elise"), ("label", "take fur_elise-3"))
    assert only_node(path, {"take": "mine"}).parameters[1] == ("label", "take mine")


def test_groups_push_namespaces_and_scope_what_they_set(tmp_path):
    path = launch_file(tmp_path, """\
        launch:
        - arg: {name: top, default: /g0}
        - let: {name: where, value: outside}
        - group:
            children:
            - push_ros_namespace: {namespace: $(var top)}
            - let: {name: where, value: inside}
            - node: {pkg: p, exec: a, name: a, param: [{name: where, value: $(var where)}]}
            - group:
                children:
                - push-ros-namespace: {namespace: left}
                - node: {pkg: p, exec: b, name: b}
                - node: {pkg: p, exec: c, name: c, namespace: deeper}
                - node: {pkg: p, exec: d, name: d, namespace: /elsewhere}
        - node: {pkg: p, exec: e, name: e, param: [{name: where, value: $(var where)}]}
        - group:
            scoped: false
            children:
            - push_ros_namespace: {namespace: kept}
            - let: {name: where, value: leaked}
        - node: {pkg: p, exec: f, name: f, param: [{name: where, value: $(var where)}]}
        """)  # fmt: skip
    nodes = {node.name: node for node in load(path)}
    assert {name: node.namespace for name, node in nodes.items()} == {
        "a": "/g0",
        "b": "/g0/left",
        "c": "/g0/left/deeper",
        "d": "/elsewhere",
        "e": None,  # the scoped group's namespace ended with it
        "f": "/kept",
    }
    assert nodes["a"].parameters == (("where", "inside"),)
    assert nodes["e"].parameters == (("where", "outside"),)
    assert nodes["f"].parameters == (("where", "leaked"),)
    assert load(path, {"top": "/"})[0].namespace == "/"


def test_a_node_becomes_the_ros2_run_command_line(tmp_path):
    path = launch_file(tmp_path, """\
        launch:
        - arg: {name: bag, default: /tmp/a bag}
        - node:
            pkg: piano_eval
            exec: record
            name: recorder
            namespace: /g1
            output: screen
            args: "-o $(var bag) --metadata 'note=two words' -x$(var bag)y"
            param:
            - {name: text, value: $(var bag)}
            - {name: empty, value: ""}
            - {name: count, value: 3}
            - {name: ratio, value: 0.5}
            - {name: flag, value: true}
            - {name: steps, value: [1, 2]}
            remap:
            - {from: piano/keyboard, to: /other/keyboard}
        """)  # fmt: skip
    assert only_node(path).command() == [
        "ros2", "run", "piano_eval", "record",
        "-o", "/tmp/a bag", "--metadata", "note=two words", "-x/tmp/a bagy",
        "--ros-args", "-r", "__node:=recorder", "-r", "__ns:=/g1",
        "-p", "text:=/tmp/a bag", "-p", "empty:=''", "-p", "count:=3", "-p", "ratio:=0.5",
        "-p", "flag:=true", "-p", "steps:=[1, 2]",
        "-r", "piano/keyboard:=/other/keyboard",
    ]  # fmt: skip
    bare = launch_file(tmp_path, "launch:\n- node: {pkg: piano_sim, exec: sim_node}\n", "b.yaml")
    assert only_node(bare).command() == ["ros2", "run", "piano_sim", "sim_node"]


@pytest.mark.parametrize("player", ["expert", "network"])
def test_if_and_unless_choose_the_entities_with_eval(tmp_path, player):
    path = launch_file(tmp_path, """\
        launch:
        - arg: {name: player, default: expert}
        - arg: {name: search, default: "false"}
        - node: {if: "$(eval \\"'$(var player)' == 'expert'\\")", pkg: piano_expert, exec: e}
        - node: {unless: "$(eval '\\\\'$(var player)\\\\' == \\\\'expert\\\\'')", pkg: p, exec: n}
        - node: {if: $(var search), pkg: p, exec: searching}
        - node: {unless: "1", pkg: p, exec: never}
        """)  # fmt: skip
    executables = [node.executable for node in load(path, {"player": player})]
    assert executables == (["e"] if player == "expert" else ["n"])
    assert [n.executable for n in load(path, {"search": "True"})] == ["e", "searching"]


@pytest.mark.parametrize(
    "text, arguments, message",
    [
        ("- arg: {name: piece}", {"peice": "x"}, "has no launch argument 'peice'"),
        ("- arg: {name: piece, description: the tune}", {},
         "required launch argument 'piece' (the tune) was not given: pass piece:=VALUE"),
        ("- arg: {name: seed, default: 0}", {}, 'quote it: default: "0"'),
        ("- let: {name: a, value: $(var nothing)}", {}, "no launch argument or let named"),
        ("- let: {name: a, value: $(env HOME)}", {}, "unsupported substitution $(env HOME)"),
        ("- let: {name: a, value: $(var a}", {}, "expected ')' closing the substitution"),
        ("- let: {name: a, value: $(eval 1/0)}", {}, "$(eval 1/0) failed: ZeroDivisionError"),
        ("- node: {pkg: p, exec: e, if: maybe}", {}, "'maybe' is not true, false, 1 or 0"),
        ("- node: {pkg: p, exec: e, respawn: 'true'}", {}, "unsupported attribute(s) of 'node'"),
        ("- include: {file: other.launch.yaml}", {}, "unsupported entity 'include'"),
        ("- node: {pkg: p, exec: e, param: [{from: params.yaml}]}", {}, "no parameter files"),
        ("- push_ros_namespace: {namespace: 9lives}", {}, "namespace '/9lives' is invalid"),
    ],
)  # fmt: skip
def test_what_it_cannot_resolve_is_refused_by_name(tmp_path, text, arguments, message):
    path = launch_file(tmp_path, "launch:\n" + text + "\n")
    with pytest.raises(LaunchFileError) as error:
        load(path, arguments)
    assert message in str(error.value)


def test_the_performance_file_chooses_the_player_and_moves_the_graph_with_its_namespace():
    expert = load(PERFORMANCE)
    assert [(n.package, n.executable) for n in expert] == [
        ("piano_eval", "record"),
        ("piano_eval", "evaluator_node"),
        ("piano_score", "score_node"),
        ("piano_expert", "expert_node"),
        ("piano_sim", "sim_node"),
    ]
    assert dict(expert[3].parameters) == {"piece": "fur_elise", "forearm_search": "false"}
    network = load(PERFORMANCE, {"player": "network", "checkpoint": "a.pt", "seed": "4"})
    # the piece too: a residual checkpoint's expert plans the score node's piece
    assert dict(network[3].parameters) == {
        "checkpoint": "a.pt",
        "seed": "4",
        "score.piece": "fur_elise",
    }
    assert network[3].executable == "policy_node"
    moved = load(PERFORMANCE, {"namespace": "/g0"})
    assert {n.namespace for n in moved} == {"/g0"} and {n.namespace for n in expert} == {"/"}
    # The nodes' topics are relative (piano/...): the recorder is told where they now are.
    recorder = moved[0].arguments
    assert recorder[recorder.index("--namespace") + 1] == "/g0/piano"
    assert expert[0].arguments[expert[0].arguments.index("--namespace") + 1] == "/piano"


def test_the_training_file_starts_one_learner_and_a_graph_per_namespace():
    nodes = load(TRAINING, {"graphs": "3", "piece": "twinkle", "samples_per_insert": "1.0"})
    learner, graphs = nodes[0], nodes[1:]
    assert (learner.executable, learner.namespace) == ("learner_node", None)
    assert dict(learner.parameters)["graphs"] == "[/g0,/g1,/g2]"
    assert dict(learner.parameters)["samples_per_insert"] == "1.0"
    assert [(n.namespace, n.executable) for n in graphs] == [
        (f"/g{k}", executable)
        for k in range(3)
        for executable in ("score_node", "policy_node", "sim_node")
    ]
    for k, policy in enumerate(n for n in graphs if n.executable == "policy_node"):
        parameters = dict(policy.parameters)
        assert parameters["follow"] == "/piano/checkpoint" and parameters["seed"] == str(k)
        assert parameters["hold_topic"] == "/piano/learner/hold"
    assert len(load(TRAINING, {"graphs": "8"})) == 1 + 3 * 8
    assert [n.namespace for n in load(TRAINING, {"learner": "false"})] == ["/g0"] * 3


def test_ros2_launch_shows_the_arguments_and_prints_the_command_lines(graph):
    shown = graph.run("ros2", "launch", "piano_graph", "performance.launch.yaml", "--show-args")
    assert shown.returncode == 0, shown.stderr
    for argument in declared_arguments(PERFORMANCE):
        assert f"    '{argument.name}':" in shown.stdout
    assert "(default: 'fur_elise')" in shown.stdout
    printed = graph.run("ros2", "launch", "piano_graph", "performance.launch.yaml",
                        "player:=network", "--print")  # fmt: skip
    assert printed.returncode == 0, printed.stderr
    assert "ros2 run piano_policy policy_node --ros-args" in printed.stdout
    assert "expert_node" not in printed.stdout
    wrong = graph.run("ros2", "launch", "piano_graph", "performance.launch.yaml", "playr:=x")
    assert wrong.returncode == 1 and "has no launch argument 'playr'" in wrong.stderr


def started_pids(process, count, timeout=30.0):
    """{label: pid} of the nodes the launch says it started, once it has named `count`."""
    deadline = time.monotonic() + timeout
    while len(found := dict(STARTED.findall(process.output))) < count:
        assert time.monotonic() < deadline and process.running(), process.output
        time.sleep(0.1)
    return {label: int(pid) for label, pid in found.items()}


def alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    return state != "Z"  # a zombie has ended


def test_ros2_launch_performs_records_and_stops_every_node_on_sigint(
    graph, tmp_path, twinkle_opening
):
    piece, steps = twinkle_opening
    bag, report = tmp_path / "bag", tmp_path / "report.json"
    launch = graph.ros2("launch", "piano_graph", "performance.launch.yaml", f"piece:={piece}",
                        "player:=expert", f"bag:={bag}", f"report:={report}")  # fmt: skip
    pids = started_pids(launch, 5)
    assert set(pids) == {"record", "evaluator_node", "score_node", "expert_node", "sim_node"}
    deadline = time.monotonic() + 180
    while not report.exists():
        assert time.monotonic() < deadline and launch.running(), launch.output
        time.sleep(0.2)
    summary = json.loads(report.read_text())
    assert summary["steps"] == steps and summary["key_f1"] > 0.5, summary
    assert all(alive(pid) for pid in pids.values()), launch.output  # the sim idles, all wait

    assert launch.stop(timeout=30) == 0, launch.output
    assert not [label for label, pid in pids.items() if alive(pid)], launch.output
    for label in pids:
        assert f"[launch] {label} exited with code 0" in launch.output
    assert "[sim_node] " in launch.output and "[evaluator_node] " in launch.output
    # the recorder closed the bag on its SIGINT: an independent reader finds every step
    with open(next(bag.glob("*.mcap")), "rb") as stream:
        reader = make_reader(stream)
        keyboard = sum(1 for _ in reader.iter_messages(topics=["/piano/keyboard"]))
        run_config = next(r for r in reader.iter_metadata() if r.name == "run_config")
    assert keyboard >= steps
    assert run_config.metadata["piece"] == str(piece) and run_config.metadata["player"] == "expert"
    metadata = yaml.safe_load((bag / "metadata.yaml").read_text())
    assert metadata["rosbag2_bagfile_information"]["message_count"] > 0


def test_ros2_launch_names_each_node_that_ends_with_its_code_or_signal(graph, tmp_path):
    path = launch_file(tmp_path, """\
        launch:
        - node: {pkg: piano_score, exec: score_node, param: [{name: piece, value: no_such}]}
        - node: {pkg: piano_score, exec: score_node, param: [{name: piece, value: twinkle}]}
        - node: {pkg: piano_eval, exec: info, args: --help}
        """)  # fmt: skip
    launch = graph.ros2("launch", path)
    pids = started_pids(launch, 3)
    launch.wait_for(r"\[launch\] score_node exited with code 2")
    launch.wait_for(r"\[launch\] info exited with code 0")
    launch.wait_for(r"\[score_node-2\] .*piece 'twinkle'", timeout=60)
    os.kill(pids["score_node-2"], signal.SIGSEGV)
    assert launch.wait(timeout=30) == 1, launch.output  # all ended, two failed
    assert "[launch] score_node-2 killed by SIGSEGV" in launch.output
    assert re.search(r"\[score_node\] score_node: .*no_such", launch.output), launch.output
    assert "[launch] failed: score_node, score_node-2" in launch.output
