"""swarm run's topologies: the hub as a Zenoh router with clients (default), or a full mesh of peers."""

from pathlib import Path

import pytest

from swarm.app.cli import main
from swarm.app.launcher import Launcher
from swarm.domain.scenario import load_scenario


def _launcher(tmp_path: Path, **kw) -> Launcher:
    return Launcher("convex", load_scenario("convex"), tmp_path, port=7447, run_id="t", **kw)


def test_by_default_the_children_are_clients_of_the_hub_and_with_mesh_its_peers(tmp_path):
    common = _launcher(tmp_path)._common()
    assert common[common.index("--mode") + 1] == "client"
    assert "--mode" not in _launcher(tmp_path, topology="mesh")._common()


def test_a_client_that_would_listen_or_has_nothing_to_connect_to_is_refused(capsys):
    assert main(["robot", "convex", "--id", "r1", "--mode", "client", "--connect", "tcp/127.0.0.1:7447", "--listen", "tcp/127.0.0.1:0"]) == 2
    assert "--mode client listens nowhere" in capsys.readouterr().err
    assert main(["coordinator", "convex", "--mode", "client"]) == 2
    assert "--mode client needs --connect" in capsys.readouterr().err


def test_an_unknown_topology_is_refused_by_name(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["run", "convex", "--topology", "star"])
    assert exc.value.code == 2
    assert "invalid choice: 'star'" in capsys.readouterr().err
