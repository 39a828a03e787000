"""Names in the compiled loop (issue 26): a component name that is no Python identifier
start (a digit first) gets a prefix, and the loop runs as the interpreter does. Written
for the mutants of loopgen.py; mock FMUs."""
from __future__ import annotations

from pathlib import Path

from fixtures.scenarios import write_chain

from ftcosim.master import check_scenario
from ftcosim.master.runner import run_wiring


def test_a_component_named_with_a_digit_first(tmp_path: Path, mocks: Path) -> None:
    path = write_chain(tmp_path, mocks, "stop = 0.5\nstep = 0.1")
    text = path.read_text().replace("components.gain]", "components.2gain]")
    path.write_text(text.replace('"int.x" = "gain.u"', '"int.x" = "2gain.u"'))
    wiring = check_scenario(path)
    compiled, interpreted = run_wiring(wiring), run_wiring(wiring, compiled=False)
    assert compiled.data.tobytes() == interpreted.data.tobytes()
    assert compiled["2gain.y"][-1] == 3.0 * compiled["int.x"][-1] != 0.0
