"""The expert's demonstration recorder: a performance through the graph, a bag to learn from."""

import json

from mcap.reader import make_reader

from piano_eval.evaluation import summary_line
from piano_graph.performance import graph_topics


def test_a_demonstration_is_a_bag_of_the_experts_performance(graph, tmp_path, twinkle_opening):
    piece, steps = twinkle_opening
    out = tmp_path / "demo"
    result = graph.run(
        "ros2", "run", "piano_expert", "demonstrate", "--piece", piece, "--out", out, timeout=300
    )
    assert result.returncode == 0, result.stdout + result.stderr
    report = json.loads((out / "report.json").read_text())
    assert report["steps"] == steps and report["key_f1"] > 0.5, report
    assert f"demonstrate: {summary_line(report)}" in result.stdout
    [mcap_file] = (out / "bag").glob("*.mcap")
    with open(mcap_file, "rb") as stream:
        messages = [(channel.topic, m) for _s, channel, m in make_reader(stream).iter_messages()]
    # every stream, however late the recorder found it (the graph waits for it to)
    assert set(graph_topics("/")) <= {topic for topic, _ in messages}
    commands = [message for topic, message in messages if topic == "/piano/command"]
    assert len(commands) == steps  # one command answered per step

    again = graph.run(
        "ros2", "run", "piano_expert", "demonstrate", "--piece", piece, "--out", out, timeout=60
    )
    assert again.returncode == 2 and "exists already" in again.stdout
