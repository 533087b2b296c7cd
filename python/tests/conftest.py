"""Shared set-up of the arm_control tests.

The whole session runs in an iceoryx2 domain of its own (``ARM_IOX_DOMAIN``,
set before any node is made and inherited by every process the tests
start), so nothing here sees, or is cleaned by, another system on the
machine; a later session (or scripts/test.sh) removes it once this
session's process has ended. Binaries come from ``target/release`` of this repository
(``ARMCTL`` overrides the armctl binary; ``ARM_BIN_DIR`` the directory of
the three processes).
"""

import glob
import os
import re
import shutil
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
BIN_DIR = Path(os.environ.get("ARM_BIN_DIR", REPO / "target" / "release"))
ARMCTL = Path(os.environ.get("ARMCTL", BIN_DIR / "armctl"))

DOMAIN = f"pytest{os.getpid()}"
os.environ["ARM_IOX_DOMAIN"] = DOMAIN


def _remove_domains_of_ended_sessions():
    """Removes the domains of earlier sessions whose process has ended.

    Not our own: iceoryx2 keeps a domain's ``*.global_mgmt`` segment (and
    looks for its root) until the process that used it exits, so a session
    cannot remove its own domain; the next session, or scripts/test.sh
    after the last one, does (as tests/leftovers.rs does for the system
    tests' domains)."""
    uid = os.geteuid()
    for p in glob.glob(f"/dev/shm/iceoryx2-{uid}-pytest*") + glob.glob(f"/dev/shm/iox2_{uid}_pytest*"):
        m = re.search(r"pytest(\d+)", os.path.basename(p))
        if not m or int(m.group(1)) == os.getpid() or os.path.exists(f"/proc/{m.group(1)}"):
            continue
        if os.path.isdir(p) and not os.path.islink(p):
            shutil.rmtree(p, ignore_errors=True)
        else:
            try:
                os.remove(p)
            except OSError:
                pass


_remove_domains_of_ended_sessions()


@pytest.fixture(scope="session")
def armctl() -> Path:
    assert ARMCTL.is_file(), (
        f"{ARMCTL} missing: build it (cargo build --release --workspace --bins --tests, "
        "as scripts/test.sh does) or set ARMCTL"
    )
    return ARMCTL


@pytest.fixture(scope="session")
def bin_dir() -> Path:
    for b in ("plant-sim", "trajectory-gen", "controller-daemon"):
        assert (BIN_DIR / b).is_file(), f"{BIN_DIR / b} missing: build the release binaries first"
    return BIN_DIR


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    # The call's report on the item, so a fixture can show the processes'
    # logs when the test failed.
    outcome = yield
    rep = outcome.get_result()
    if rep.when == "call":
        item.rep_call = rep
