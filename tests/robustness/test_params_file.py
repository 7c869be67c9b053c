"""The parameter file is never left corrupted: ``fcservice run --params FILE`` SIGKILLed while a
ground station sends PARAM_SETs as fast as it can, and the atomic write itself.

`save_params` writes the whole store to a temporary file in the same folder, fsyncs it and
renames it over the old one (``os.replace``, atomic on POSIX), and the service answers a
PARAM_SET only after that. So after a kill at any moment the file is a whole JSON object that
`load_params` accepts, a snapshot of one moment (both parameters of a pair written together
or the first alone), and holds at least every value the ground station had been told was set.
"""

from __future__ import annotations

import asyncio
import json
import os

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from fcservice.service.params import ParamStore, load_params, save_params
from plant.link import MavlinkLink, free_local_port
from support.processes import start_service

REAL32 = mavlink.MAV_PARAM_TYPE_REAL32
# Two parameters set in pairs: step k sets FIRST to 10 + k/100 and then SECOND to 1 + k/100.
FIRST, SECOND = "FC_TILT_MAX", "FC_TEL_HZ"
KILLS = 3


def _step_of(name: str, value: float) -> int:
    return round((value - (10.0 if name == FIRST else 1.0)) * 100)


async def _answered(link: MavlinkLink, timeout: float) -> None:
    """Until the service answers a PARAM_REQUEST_READ (it is up and reading its port)."""
    async with asyncio.timeout(timeout):
        while True:
            link.send(link.mav.param_request_read_encode(1, 191, FIRST.encode(), -1))
            try:
                async with asyncio.timeout(0.5):
                    async for rx in link.messages():
                        if rx.msg.get_type() == "PARAM_VALUE":
                            return
            except TimeoutError:
                pass


async def _flood_then_kill(port: int, service, kill_after: float) -> tuple[int, int]:
    """Send PARAM_SET pairs until `kill_after` s, SIGKILL the service; (pairs sent, highest
    step of FIRST the service acknowledged)."""
    acked = 0
    async with await MavlinkLink.open(f"udpout:127.0.0.1:{port}", system=255, component=190) as gcs:
        await _answered(gcs, 30.0)

        async def listen() -> None:
            nonlocal acked
            async for rx in gcs.messages():
                if rx.msg.get_type() == "PARAM_VALUE" and rx.msg.param_id == FIRST:
                    acked = max(acked, _step_of(FIRST, rx.msg.param_value))

        listener = asyncio.create_task(listen())
        sent, deadline = 0, asyncio.get_running_loop().time() + kill_after
        while asyncio.get_running_loop().time() < deadline:
            sent += 1
            gcs.send(gcs.mav.param_set_encode(1, 191, FIRST.encode(), 10.0 + sent / 100, REAL32))
            gcs.send(gcs.mav.param_set_encode(1, 191, SECOND.encode(), 1.0 + sent / 100, REAL32))
            await asyncio.sleep(0.002)  # at most 500 pairs/s: faster only fills the socket buffer
        service.kill()  # SIGKILL: no handler runs, no file is closed
        await asyncio.to_thread(service.wait, 10)
        listener.cancel()
    return sent, acked


async def test_a_service_killed_amid_param_sets_leaves_a_whole_recent_file(tmp_path) -> None:
    path = tmp_path / "params.json"
    initial = ParamStore.defaults().with_values({"FC_CTRL": 2, FIRST: 10.0, SECOND: 1.0})
    save_params(initial, path)
    rng = np.random.default_rng(8)
    for round_ in range(KILLS):
        port = free_local_port()
        service = start_service(port, tmp_path / "runs", "--params", str(path))
        try:
            sent, acked = await _flood_then_kill(port, service, kill_after=float(rng.uniform(0.5, 2.0)))
        finally:
            if service.poll() is None:
                service.kill()
            service.communicate()
        text = path.read_text()
        store = load_params(path)  # whole JSON, every value in range
        assert json.loads(text) == dict(store.values)
        first, second = _step_of(FIRST, store[FIRST]), _step_of(SECOND, store[SECOND])
        assert acked <= first <= sent, (round_, acked, first, sent)
        assert first - second in (0, 1), (first, second)  # one moment's snapshot
        others = {name: value for name, value in store.values.items() if name not in (FIRST, SECOND)}
        assert others == {name: value for name, value in initial.values.items() if name not in (FIRST, SECOND)}
        print(f"kill {round_}: {sent} pairs sent, {acked} acknowledged, the file holds step {first}/{second}")
        initial = store  # the next service starts from what the last one left


def test_save_params_fsyncs_a_temporary_file_then_renames_it_over_the_old(tmp_path, monkeypatch) -> None:
    path = tmp_path / "params.json"
    old = ParamStore.defaults().with_values({FIRST: 20.0})
    save_params(old, path)
    calls: list[tuple] = []
    fsync, replace = os.fsync, os.replace
    def record_fsync(fd: int) -> None:
        calls.append(("fsync", os.readlink(f"/proc/self/fd/{fd}")))
        fsync(fd)

    def record_replace(src, dst) -> None:
        calls.append(("replace", str(src), str(dst)))
        replace(src, dst)

    monkeypatch.setattr(os, "fsync", record_fsync)
    monkeypatch.setattr(os, "replace", record_replace)
    save_params(old.with_value(FIRST, 30.0), path)
    (_, synced), (_, source, target) = calls
    assert synced == source != target == str(path)  # the temporary file is synced before it is renamed
    assert os.path.dirname(source) == str(tmp_path)  # same folder: same file system, so the rename is atomic
    assert load_params(path)[FIRST] == 30.0 and sorted(p.name for p in tmp_path.iterdir()) == ["params.json"]

    # WHEN the write fails (disk full, a crash before the rename) THEN the old file stands, no litter
    def full(fd: int) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "fsync", full)
    with pytest.raises(OSError, match="No space left"):
        save_params(old.with_value(FIRST, 40.0), path)
    assert load_params(path)[FIRST] == 30.0 and sorted(p.name for p in tmp_path.iterdir()) == ["params.json"]
