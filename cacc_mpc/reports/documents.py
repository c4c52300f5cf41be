"""The documents of ``docs/``, by name: what ``cacc-mpc docs NAME|all --out DIR`` writes.

Every entry is a module of this package with ``write(out_dir, progress=None, ...) -> Path``;
``template`` names the shipped template it fills (None: the module builds its Markdown from
tables), ``outputs`` what it writes into ``out_dir``. The order is cheapest first, so
``all`` shows the quick ones before the hour-long ones; ``minutes`` is the rough cost on two
cores (the MPC's time-gap study is cached beside its document, else about 15 minutes more).
"""

from __future__ import annotations

import importlib
import inspect
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType


@dataclass(frozen=True)
class Document:
    """One page of ``docs/`` and the module that writes it."""

    name: str
    outputs: tuple[str, ...]
    template: str | None
    minutes: float

    @property
    def module(self) -> ModuleType:
        """The module of this package named ``name`` that writes the page, imported when first
        asked for: listing the documents (``cacc-mpc --help``) imports none of their runs."""
        return importlib.import_module(f"{__package__}.{self.name}")

    def write(
        self, out_dir: Path, progress: Callable[[str], None] | None = None, cache_dir: Path | None = None
    ) -> Path:
        """Compute the document and write it into ``out_dir``; returns the Markdown file.
        ``cache_dir``: the result cache of the paper's runs, for the modules whose ``write``
        takes one (:func:`cacc_mpc.studies.paper_runs.run_jobs`); the others compute as ever."""
        write = self.module.write
        if cache_dir is not None and "cache_dir" in inspect.signature(write).parameters:
            return Path(write(Path(out_dir), progress=progress, cache_dir=cache_dir))
        return Path(write(Path(out_dir), progress=progress))


DOCUMENTS: dict[str, Document] = {
    d.name: d
    for d in (
        Document("paper_reproduction", ("paper_reproduction.md",), "paper_reproduction.md", 1),
        Document("maneuvers", ("maneuvers.md",), "maneuvers.md", 1),
        Document("safety_oracles", ("safety_oracles.md",), None, 1),
        Document("traffic", ("traffic.md",), None, 1),
        Document("degraded_modes", ("degraded_modes.md",), None, 3),
        Document(
            "detailed_plant",
            (
                "detailed_plant.md",
                "figures/detailed_plant_step_response.png",
                "figures/detailed_plant_traction.png",
                "figures/detailed_plant_paper_runs.png",
            ),
            "detailed_plant.md",
            3,
        ),
        Document("loop_speed", ("loop_speed.md",), None, 3),
        Document("sumo", ("sumo.md", "figures/sumo_study.png", "figures/sumo_space_time.png"), None, 11),
        Document("mpc_connected", ("mpc_connected.md",), None, 15),
        Document("plant_comparison", ("plant_comparison.md",), None, 5),
        Document("studies_throughput", ("studies.md",), None, 10),
        Document("solve_time", ("solve_time_bench.md", "solve_time_bench.json"), None, 5),
        Document("mpc", ("mpc.md", "mpc_time_gap_study.csv"), "mpc.md", 10),
    )
}
"""Document name → :class:`Document`, cheapest first."""
