"""The PX4 harness itself: PX4 boots on a free instance and answers the client that sends first."""

from __future__ import annotations

import os
import shutil
import time

import pytest
from px4_harness import PX4_DIR, PX4_MISSING, fixture_px4_factory  # noqa: F401
from pymavlink import mavutil

from sitl_plant.px4 import (
    Px4Link,
    Px4Unavailable,
    find_px4,
    reserve_instance,
    runnable_copy,
    start_px4,
)


def test_px4_sih_answers_on_its_own_offboard_port(px4_sih):
    # GIVEN PX4 SIH started by the harness
    m = mavutil.mavlink_connection(px4_sih.offboard_url, source_system=245, source_component=191)
    try:
        # WHEN a client sends a heartbeat to PX4's offboard port
        hb = None
        deadline = time.monotonic() + 30.0  # wall-clock cap only; PX4 answers within ~1 s
        while hb is None and time.monotonic() < deadline:
            m.mav.heartbeat_send(18, 8, 0, 0, 0)
            hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=1.0)
        # THEN PX4 answers that socket, as system N+1, autopilot PX4, quadrotor
        assert hb is not None, px4_sih.console()[-2000:]
        assert hb.get_srcSystem() == px4_sih.sysid
        assert hb.autopilot == mavutil.mavlink.MAV_AUTOPILOT_PX4
        assert hb.type == mavutil.mavlink.MAV_TYPE_QUADROTOR
    finally:
        m.close()


def test_px4_console_commands_work(px4_sih):
    out = px4_sih.command("param", "show", "SIH_MASS")
    assert "SIH_MASS" in out.stdout, out.stdout + out.stderr


def test_px4_answers_only_its_first_client_and_the_hub_shares_it(px4_factory):
    # GIVEN a fresh PX4 SIH: a first client on its GCS port is answered ...
    px4 = px4_factory("sih")
    direct = px4.gcs_url
    with Px4Link(direct, px4.sysid) as first:
        first.wait_clock(wall_cap_s=30.0)
    # ... but a second client on the same port, after the first is gone, is not
    with Px4Link(direct, px4.sysid) as second:
        with pytest.raises(Px4Unavailable):
            second.wait_clock(wall_cap_s=3.0)  # PX4 streams at 50 Hz: 3 s is ample
    # WHEN the offboard link (not yet used) is put behind a hub
    px4.share_links()
    assert px4.offboard_url != f"udpout:127.0.0.1:{px4.ports['offboard_listen']}"
    # THEN clients one after the other, and two at once, all get PX4's stream
    for _ in range(2):
        with Px4Link(px4.offboard_url, px4.sysid) as c:
            assert c.wait_clock(wall_cap_s=30.0) > 0.0
    with Px4Link(px4.offboard_url, px4.sysid) as a, Px4Link(px4.offboard_url, px4.sysid) as b:
        ta, tb = a.wait_clock(30.0), b.wait_clock(30.0)
        assert abs(ta - tb) < 5.0


@pytest.mark.px4
def test_px4_runnable_copy_from_a_read_only_bundle_with_lost_symlinks(tmp_path):
    if PX4_DIR is None:
        pytest.skip(PX4_MISSING)
    # GIVEN a read-only bundle whose bin/px4-* aliases are 3-byte files reading "px4"
    bundle = tmp_path / "shared" / "px4-sitl"
    shutil.copytree(PX4_DIR, bundle, symlinks=False)
    aliases = [p for p in (bundle / "bin").iterdir() if p.name.startswith("px4-")]
    assert aliases
    for p in aliases:
        p.unlink()
        p.write_text("px4")
    for p in [bundle.parent, bundle, *bundle.rglob("*")]:
        p.chmod(p.stat().st_mode & ~0o222)
    try:
        # WHEN a runnable copy is made into a fresh cache
        home = runnable_copy(bundle, cache_root=tmp_path / "cache")
        # THEN every alias is a symlink to px4, the launcher runs, and it is reused
        for p in aliases:
            q = home / "bin" / p.name
            assert q.is_symlink() and os.readlink(q) == "px4"
        assert os.access(home / "px4-sitl", os.X_OK) and os.access(home / "bin" / "px4", os.X_OK)
        assert runnable_copy(bundle, cache_root=tmp_path / "cache") == home
        # and a read-only cache falls back to the temporary directory with a clear error
        # only if that fails too
        ro = tmp_path / "ro-cache"
        ro.mkdir()
        ro.chmod(0o555)
        if os.geteuid() != 0:  # root writes anywhere
            with pytest.raises(Px4Unavailable, match="cannot make a runnable copy"):
                runnable_copy(bundle, cache_root=ro)
    finally:
        for p in [bundle.parent, bundle, *bundle.rglob("*")]:
            if not p.is_symlink():
                p.chmod(p.stat().st_mode | 0o700)


def test_find_px4_names_where_it_looked(monkeypatch, tmp_path):
    monkeypatch.setenv("PX4_SITL_DIR", str(tmp_path / "nowhere"))
    where, why = find_px4()
    assert where is None and str(tmp_path / "nowhere") in why and "PX4_SITL_DIR" in why


def test_start_px4_releases_a_handed_in_instance_when_it_cannot_start(tmp_path):
    n, lock = reserve_instance(lock_dir=tmp_path, only=18)
    with pytest.raises(ValueError, match="speed"):
        start_px4("sih", instance=n, lock=lock, speed=0.0)
    assert lock.closed
    n, lock = reserve_instance(lock_dir=tmp_path, only=18)  # free again
    lock.close()
