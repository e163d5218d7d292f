"""``facedrive batch --scheduler``: a bad or unreachable address is a named error, exit 2, quickly (issue 17).

The class: the address is checked before any work (scheme, host, numeric port in range);
the wait for the scheduler, then for its first worker, is bounded by
``--scheduler-timeout``; every failure names ``--scheduler`` and the address.
"""

from __future__ import annotations

import json
import socket
import time

import pytest

import facedrive as fd
from facedrive.cli import main

pytest.importorskip("distributed", reason="facedrive batch needs dask[distributed]")

from facedrive.batch import scheduler_address  # noqa: E402


@pytest.mark.parametrize("address", ["", " ", "garbage", "tcp://", "tcp://:8786", "tcp://host", "tcp://host:",
                                     "tcp://host:port", "tcp://host:0", "tcp://host:65536", "tcp://host:-1",
                                     "tcp://host:99999999999999999999", "tcp://host:8786 ", "tcp://ho st:8786",
                                     "http://host:8786", "ftp://host:8786", "tcp://host:８７８６", "tcp://-host-:1",
                                     "tcp://host:1/extra", "tcp://host:1\n", "inproc://"])
def test_a_malformed_address_is_refused_before_any_work(tmp_path, capsys, address):
    with pytest.raises(fd.FaceDriveError, match="^--scheduler "):
        scheduler_address(address)
    # from the command line: refused before the manifest is even read (it does not exist)
    code = main(["batch", str(tmp_path / "no-such-manifest.json"), "-o", str(tmp_path / "out"),
                 "--scheduler", address])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("facedrive: error: --scheduler ") and repr(address) in err, err
    assert "no-such-manifest" not in err and not (tmp_path / "out").exists()


@pytest.mark.parametrize("address, expected", [("10.0.0.5:8786", "tcp://10.0.0.5:8786"),
                                               ("tcp://head-node.example:8786", "tcp://head-node.example:8786"),
                                               ("tls://[::1]:8786", "tls://[::1]:8786"),
                                               ("ws://localhost:00080", "ws://localhost:80")])
def test_well_formed_addresses_pass(address, expected):
    assert scheduler_address(address) == expected


@pytest.mark.parametrize("timeout", ["0", "-1", "nan", "inf"])
def test_the_timeout_must_be_a_positive_number(tmp_path, capsys, timeout):
    code = main(["batch", str(tmp_path / "m.json"), "-o", str(tmp_path / "out"), "--scheduler", "tcp://h:1",
                 "--scheduler-timeout", timeout])
    assert code == 2 and "--scheduler-timeout" in capsys.readouterr().err


@pytest.fixture
def manifest(tmp_path):
    path = tmp_path / "manifest.json"
    path.write_text(json.dumps({"takes": [{"take": "t.trc", "mesh": "m.obj", "map": "map.json", "output": "t.npz"}]}))
    return path


def _closed_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]  # closed again when the block ends: nothing listens there


def test_a_closed_port_is_a_named_error_within_the_timeout(tmp_path, capsys, manifest):
    address = f"tcp://127.0.0.1:{_closed_port()}"
    started = time.perf_counter()
    code = main(["batch", str(manifest), "-o", str(tmp_path / "out"), "--scheduler", address,
                 "--scheduler-timeout", "1"])
    elapsed = time.perf_counter() - started
    err = capsys.readouterr().err
    assert code == 2, err
    last = err.strip().splitlines()[-1]
    assert last.startswith(f"facedrive: error: --scheduler {address}: cannot connect within 1 s"), err
    assert "internal error" not in err and "Traceback" not in err
    assert elapsed < 30  # bounded by the option (1 s), not by dask's own 30 s default


def test_a_scheduler_without_workers_is_a_named_error(tmp_path, capsys, manifest):
    from distributed import LocalCluster

    with LocalCluster(n_workers=0, processes=False, dashboard_address=None, protocol="tcp", host="127.0.0.1") as cluster:
        address = cluster.scheduler_address
        code = main(["batch", str(manifest), "-o", str(tmp_path / "out"), "--scheduler", address,
                     "--scheduler-timeout", "1"])
    err = capsys.readouterr().err
    assert code == 2, err
    last = err.strip().splitlines()[-1]
    assert last.startswith(f"facedrive: error: --scheduler {address}: the scheduler has no worker after 1 s"), err
