"""The house rules: declared layers (import-linter), one contract, and what must run without ROS."""
import ast
import subprocess
import sys
from pathlib import Path

import pytest

from rig_interfaces import contract as c
from rig_interfaces.status import Status
from tests.logs import write_event_log

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = tuple(sorted(p.name for p in ROOT.iterdir() if (p / "__init__.py").is_file()))  # every package here
# The words of the contract. Each is defined once: in the contract, or in the core whose vocabulary it is.
DEFINED_IN = {
    **{t: "rig_interfaces/contract.py" for t in c.TOPIC_TYPES},
    **{k.value: "stim_encoder/encoding.py" for k in c.FrameKind},
    **{k.value: "stim_encoder/encoding.py" for k in c.Condition},
    **{e.value: "rig_interfaces/contract.py" for e in c.EventName},
    **{s.value: "rig_interfaces/status.py" for s in Status},
}
# where the same word legitimately means something else: agent outcomes are the decoder's own vocabulary;
# matplotlib's fmt="none"; the in-silico culture's counters of the feedback it infers from pulses alone (it
# never sees a frame's kind). (Role names such as "agent" are ordinary words: see the node-name test below.)
ALSO_DEFINED = {"hit": {"agent_node/decoding.py"}, "miss": {"agent_node/decoding.py"},
                "none": {"experiment/figures.py"},
                "predictable": {"cl_bridge/culture.py"}, "unpredictable": {"cl_bridge/culture.py"},
                "stopped": {"cl_bridge/neural_record.py"}}  # there: cl-sdk's Recording.status, not the status pipe's


def string_constants(path: Path):
    tree = ast.parse(path.read_text(), str(path))
    docstrings = {id(n.body[0].value) for n in ast.walk(tree)
                  if isinstance(n, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)) and n.body
                  and isinstance(n.body[0], ast.Expr) and isinstance(n.body[0].value, ast.Constant)}
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docstrings:
            yield node.lineno, node.value


def test_no_module_spells_a_topic_kind_event_role_or_condition_by_hand():
    offences = []
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            rel = str(path.relative_to(ROOT))
            for line, text in string_constants(path):
                home = DEFINED_IN.get(text)
                if home and rel != home and rel not in ALSO_DEFINED.get(text, ()):
                    offences.append(f"{rel}:{line} spells {text!r} (use the name defined in {home})")
    assert offences == []


def test_the_word_check_would_catch_a_hand_spelled_topic(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text('"""doc: /pong/state is fine here"""\nTOPIC = "/pong/state"\n')
    assert [t for _, t in string_constants(bad)] == ["/pong/state"]


def test_import_contracts_hold():
    """The layers and forbidden imports declared in pyproject.toml ([tool.importlinter])."""
    lint = Path(sys.executable).with_name("lint-imports")
    r = subprocess.run([str(lint), "--no-cache"], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "broken" not in r.stdout.lower().replace("0 broken", "")


def test_every_node_takes_its_name_from_the_contract_roles():
    for node in ("pong_game_node/node.py", "stim_encoder/node.py", "agent_node/node.py", "recorder/node.py",
                 "recorder/replay.py"):
        tree = ast.parse((ROOT / node).read_text())
        calls = [n for n in ast.walk(tree) if isinstance(n, ast.Call) and isinstance(n.func, ast.Attribute)
                 and n.func.attr == "__init__" and isinstance(n.func.value, ast.Call)]  # super().__init__(...)
        assert len(calls) == 1 and ast.unparse(calls[0].args[0]).startswith("c.NodeRole."), node


def test_every_node_adapter_stays_small():
    for node in ("pong_game_node/node.py", "stim_encoder/node.py", "agent_node/node.py", "recorder/node.py"):
        lines = len((ROOT / node).read_text().splitlines())
        assert lines < 150, f"{node} has {lines} lines: move behaviour into its core"


# Python run with rclpy (and the ROS message packages) made unimportable, as on a machine without ROS.
NO_ROS = ("import sys\n"
          "for m in ('rclpy', 'sensor_msgs', 'geometry_msgs', 'rosgraph_msgs', 'std_msgs', 'builtin_interfaces'):\n"
          "    sys.modules[m] = None\n"
          "from rig.cli import main\n"
          "sys.exit(main(sys.argv[1:]))\n")


def rig_without_ros(*args, cwd=ROOT):
    return subprocess.run([sys.executable, "-c", NO_ROS, *args], capture_output=True, text=True, cwd=cwd,
                          timeout=600)


@pytest.fixture(scope="module")
def in_process_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("noros") / "run"
    r = rig_without_ros("run", "--in-process", "--episodes", "5", "--seed", "3", "--out", str(out))
    return r, out


def test_blocked_ros_really_is_blocked():
    r = subprocess.run([sys.executable, "-c", NO_ROS.replace("from rig.cli import main\nsys.exit(main(sys.argv[1:]))",
                                                              "import rclpy")], capture_output=True, text=True)
    assert r.returncode != 0 and "ModuleNotFoundError" in r.stderr or "ImportError" in r.stderr


@pytest.mark.slow  # out of the fast tier: seconds of CPU (issue 17's measurement)
def test_run_in_process_works_without_ros(in_process_run):
    r, out = in_process_run
    assert r.returncode == 0, r.stderr
    assert (out / "episodes.csv").is_file() and "COMPLETE" in r.stdout


@pytest.mark.slow  # out of the fast tier: seconds of CPU (issue 17's measurement)
def test_experiment_and_report_work_without_ros(tmp_path):
    r = rig_without_ros("experiment", "--groups", "random,CFL-2", "--seeds", "2", "--episodes", "6", "--jobs", "1",
                        "--no-progress", "--out", str(tmp_path / "sweep"))
    assert r.returncode == 0, r.stderr
    r = rig_without_ros("report", str(tmp_path / "sweep"))
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "sweep" / "report.md").is_file()


@pytest.mark.slow  # out of the fast tier: seconds of CPU (issue 17's measurement)
def test_analyze_works_without_ros(tmp_path):
    log = write_event_log(tmp_path / "session.mcap", rallies_hits=(2, 0, 1))
    r = rig_without_ros("analyze", str(log), "--plot", str(tmp_path / "plot.png"))
    assert r.returncode == 0, r.stderr
    assert "rallies: 3  hits: 3" in r.stdout and (tmp_path / "plot.png").is_file()
