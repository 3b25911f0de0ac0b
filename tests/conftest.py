"""Session-wide test settings."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest


@pytest.fixture(autouse=True, scope="session")
def _private_design_cache(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """Every test's designs go to one temporary design cache, never the user's
    (``~/.cache/groundstation``); tests that test the cache pass their own directory."""
    if os.environ.get("PYTEST_XDIST_WORKER"):  # one cache for the workers of this run
        folder = tmp_path_factory.getbasetemp().parent / "design-cache"
        folder.mkdir(exist_ok=True)
    else:
        folder = tmp_path_factory.mktemp("design-cache")
    folder.chmod(0o700)
    mp = pytest.MonkeyPatch()
    mp.setenv("GROUNDSTATION_CACHE_DIR", str(folder))
    yield folder
    mp.undo()


# --- pytest-xdist: timing-sensitive tests run alone, after all the others ------------------
#
# The README's command runs the suite on two workers (`pytest -n 2 --dist loadgroup`). Tests
# whose outcome depends on the wall clock (real-time flights over the mock link or UDP, the
# no-climb bound in real time, paced benches, CPU burners, headless Chromium) carry
# `@pytest.mark.serial`; under `--dist loadgroup` they form one group that is held back until
# every other test has finished and every other worker has exited, then runs on the one worker
# left, alone on the machine, as in a plain `pytest`. The other tests are handed out a module
# at a time, so a module-scoped fixture is built once. Without xdist nothing changes.

SERIAL_GROUP = "serial"


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        if item.get_closest_marker("serial") is not None:
            item.add_marker(pytest.mark.xdist_group(SERIAL_GROUP))


@pytest.hookimpl(optionalhook=True)
def pytest_xdist_make_scheduler(config: pytest.Config, log):  # noqa: ANN001, ANN201
    if config.getvalue("dist") != "loadgroup":
        return None
    from xdist.scheduler import LoadScopeScheduling

    class SerialLast(LoadScopeScheduling):
        """Module-scoped units; the ``serial`` group last, on one worker, the others gone."""

        def __init__(self, config: pytest.Config, log) -> None:  # noqa: ANN001
            super().__init__(config, log)
            self.serial_node = None

        def add_node_collection(self, node, collection, group_names=None) -> None:  # noqa: ANN001
            if group_names is not None:
                collection = [
                    f"{nodeid}@{SERIAL_GROUP}" if group == SERIAL_GROUP else nodeid
                    for nodeid, group in zip(collection, group_names, strict=True)
                ]
            super().add_node_collection(node, collection)

        def _split_scope(self, nodeid: str) -> str:
            if nodeid.endswith(f"@{SERIAL_GROUP}"):
                return SERIAL_GROUP
            return nodeid.split("::", 1)[0]  # the module

        def _assign_work_unit(self, node) -> None:  # noqa: ANN001
            """The next module; the serial group only when it is all that is left and this
            worker is alone."""
            rest = [scope for scope in self.workqueue if scope != SERIAL_GROUP]
            if rest:
                self.workqueue.move_to_end(rest[0], last=False)
            elif self.serial_node is not node or len(self.assigned_work) > 1:
                return
            else:
                self.workqueue.move_to_end(SERIAL_GROUP, last=False)
            super()._assign_work_unit(node)

        def _reschedule(self, node) -> None:  # noqa: ANN001
            if node.shutting_down or node not in self.registered_collections:
                return
            if list(self.workqueue) == [SERIAL_GROUP]:
                # Only the serial group is left: one worker keeps it for later (its last
                # queued test waits with it), every other one finishes what it has and exits.
                if self.serial_node is None:
                    self.serial_node = node
                if node is not self.serial_node:
                    node.shutdown()
                    return
                self._assign_work_unit(node)  # sent once the others have exited
                return
            super()._reschedule(node)

        def remove_node(self, node):  # noqa: ANN001, ANN201
            crashed = super().remove_node(node)
            if node is self.serial_node:
                self.serial_node = None
            for other in list(self.assigned_work):
                self._reschedule(other)
            return crashed

    return SerialLast(config, log)
