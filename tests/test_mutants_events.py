"""Events on a finer grid (issue 26): step control counts steps in grid units of min_step,
so every event window is moved onto that grid (Event.regridded), open ends kept open.
Written for the mutants of events.py; mock FMUs."""
from __future__ import annotations

from pathlib import Path

from fixtures.scenarios import write_chain

import ftcosim

EVENTS = """
[[events]]
target = "gain.u"
action = "override"
value = 5.0
start = 0.3
[[events]]
target = "int.u"
action = "override"
value = 2.0
start = 0.5
stop = 0.7
"""


def test_windows_on_the_grid_of_min_step_are_the_same_times(tmp_path: Path,
                                                            mocks: Path) -> None:
    # the mocks cannot roll back: step control falls back to fixed steps of h = 0.1 s,
    # counted in units of min_step = 0.025 s (4 per step), events regridded by 4
    fine = write_chain(tmp_path, mocks, 'stop = 1.0\nstep = 0.1\nextrapolation = 1\n'
                       'step_control = "adaptive"\nmin_step = 0.025\nmax_step = 0.1\n'
                       "atol = 1e-3\nrtol = 1e-3", EVENTS, name="fine.toml")
    plain = write_chain(tmp_path, mocks, "stop = 1.0\nstep = 0.1", EVENTS, name="plain.toml")
    a, b = ftcosim.run(fine), ftcosim.run(plain)
    assert a.meta["step_control"]["grid_unit_s"] == 0.025
    assert a.data.tobytes() == b.data.tobytes()
    assert list(b["gain.y"][4:]) == [15.0] * 7  # the open window lasts to the end
