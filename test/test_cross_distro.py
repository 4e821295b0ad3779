"""A log written under one ROS 2 distribution replays and verifies under the other.

Needs both project venvs (.venv-jazzy and .venv-kilted) set up and up to date (`make setup` for
both); skipped otherwise, so it runs in CI during the second distribution's `make test` (.ci/run
does both).
In each direction the writer venv runs `parerr demo` (the real node, as `make run` does), and the
reader venv runs `parerr replay --verify`, a plain `parerr replay`, and reads the schemas and
type hashes back: they are the writer's, not the reader's.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
VENVS = {distro: ROOT / f".venv-{distro}" for distro in ("jazzy", "kilted")}
HERE = next((d for d, v in VENVS.items() if Path(sys.prefix).resolve() == v.resolve()), None)


def _up_to_date(distro: str) -> bool:
    """Whether ``make setup ROS_DISTRO=distro`` has nothing to do (``make -q``: no command runs)."""
    if not (VENVS[distro] / ".stamp-kernel").is_file():
        return False
    query = ["make", "-q", "-C", str(ROOT), f"ROS_DISTRO={distro}", "setup"]
    return subprocess.run(query, capture_output=True).returncode == 0


pytestmark = [
    pytest.mark.process,
    pytest.mark.skipif(
        HERE is None or not all(_up_to_date(d) for d in VENVS),
        reason="needs both .venv-jazzy and .venv-kilted set up and up to date "
        "(make setup ROS_DISTRO=jazzy; make setup ROS_DISTRO=kilted)",
    ),
]

# What a reader finds in the log: per schema its definition text, per channel its type hash.
READ_LOG = """
import json, sys
from mcap.reader import make_reader
with open(sys.argv[1], "rb") as f:
    summary = make_reader(f).get_summary()
print(json.dumps({
    "schemas": {s.name: s.data.decode() for s in summary.schemas.values()},
    "hashes": {summary.schemas[c.schema_id].name: c.metadata.get("topic_type_hash", "")
               for c in summary.channels.values()},
}))
"""

# What the writer's own installation says about those types.
OWN_TYPES = """
import json, sys
from parerr_ros.logs.types import message_definition, type_hash
names = json.loads(sys.argv[1])
print(json.dumps({n: [message_definition(n), type_hash(n)] for n in names}))
"""


def env_for(distro: str) -> dict:
    """The environment for a python of ``distro``'s venv: without this venv's library path and
    bootstrap marker, so that venv's ros-wheels bootstrapper sets up its own libraries."""
    env = dict(os.environ)
    env.pop("_ROS_WHEELS_BOOTSTRAP_COMPLETE", None)
    own = str(Path(sys.prefix).resolve())
    parts = [p for p in env.get("LD_LIBRARY_PATH", "").split(os.pathsep) if p]
    env["LD_LIBRARY_PATH"] = os.pathsep.join(p for p in parts if not p.startswith(own))
    env["ROS_DISTRO"] = distro
    return env


def run(distro: str, *args: str, timeout: float = 180) -> subprocess.CompletedProcess:
    return subprocess.run(
        list(args),
        cwd=ROOT,
        env=env_for(distro),
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def python(distro: str, code: str, *args: str) -> dict:
    done = run(distro, str(VENVS[distro] / "bin/python"), "-c", code, *args)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


@pytest.mark.parametrize("writer", ["jazzy", "kilted"])
def test_log_of_one_distro_replays_and_verifies_under_the_other(tmp_path, writer):
    reader = "kilted" if writer == "jazzy" else "jazzy"
    log = tmp_path / f"demo-{writer}.mcap"
    demo = run(writer, str(VENVS[writer] / "bin/parerr"), "demo", "--log", str(log))
    assert demo.returncode == 0, demo.stdout + demo.stderr
    assert log.is_file()

    parerr = str(VENVS[reader] / "bin/parerr")
    verify = run(reader, parerr, "replay", str(log), "--verify")
    assert verify.returncode == 0, verify.stdout + verify.stderr
    assert "verified 6 poses" in verify.stdout and "0 differ" in verify.stdout, verify.stdout

    replay = run(reader, parerr, "replay", str(log), "--rate", "0", "--wait", "0.5")
    assert replay.returncode == 0, replay.stderr
    assert "replayed 6 poses" in replay.stdout, replay.stdout

    found = python(reader, READ_LOG, str(log))
    names = sorted(found["schemas"])
    assert "parerr_msgs/msg/PoseError" in names and "geometry_msgs/msg/PoseStamped" in names
    written = python(writer, OWN_TYPES, json.dumps(names))
    for name in names:
        definition, type_hash = written[name]
        assert found["schemas"][name] == definition, name
        assert found["hashes"][name] == type_hash and type_hash.startswith("RIHS01_"), name
    # Not vacuous: the two distributions' definitions differ (comments of std_msgs/Header and
    # builtin_interfaces/Time, which PoseError and PoseStamped include), their hashes do not.
    own = python(reader, OWN_TYPES, json.dumps(names))
    assert any(own[n][0] != written[n][0] for n in names)
    assert all(own[n][1] == written[n][1] for n in names)
