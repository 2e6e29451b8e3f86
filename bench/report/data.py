"""The run's data as the report reads it: ``RunData`` and ``load_run`` (run.json and the parquet files)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from ldbench.bench import ConfigError

TIMING_SAMPLES_FILE = "timing_samples.parquet"  # optional: set, method_key, instance, round, solve_ns


@dataclass
class RunData:
    """One results directory: ``meta`` (run.json), ``solutions`` (one row per instance x method
    configuration), ``timings`` (per set x method), ``invariance`` (per set x method x check), where the
    run recorded them ``timing_samples`` (per timed instance and round), and where the directory holds
    closed-loop runs (``ldbench simulate``) ``simulation`` (one row per scenario x method x step) with its
    ``simulation_meta`` (simulation.json). A directory with closed-loop runs only has empty ``solutions``
    and takes its ``meta`` from simulation.json."""

    directory: Path
    meta: dict
    solutions: pd.DataFrame
    timings: pd.DataFrame | None = None
    invariance: pd.DataFrame | None = None
    timing_samples: pd.DataFrame | None = None
    simulation: pd.DataFrame | None = None
    simulation_meta: dict = field(default_factory=dict)
    damaged: list[str] = field(default_factory=list)  # damaged chunks of an interrupted run, skipped
    _set_meta: dict = field(default_factory=dict, repr=False)
    _sets: dict = field(default_factory=dict, repr=False)

    @property
    def run_id(self) -> str:
        return str(self.meta.get("run_id") or self.directory.name)

    @property
    def method_keys(self) -> list[str]:
        return sorted(self.solutions["method_key"].unique())

    @property
    def simulation_method_keys(self) -> list[str]:
        return [] if self.simulation is None else sorted(self.simulation["method_key"].unique())

    @property
    def sets(self) -> list[str]:
        """Set names in the order of the run's configuration (then any others, sorted)."""
        present = list(dict.fromkeys(self.solutions["set"]))
        order = [s for s in _configured_sets(self.meta) if s in present]
        return order + sorted(s for s in present if s not in order)

    def set_options(self, name: str) -> dict:
        entry = (self.meta.get("sets") or {}).get(name)
        return dict(entry.get("options", {})) if isinstance(entry, dict) else {}

    def set_meta(self, name: str) -> dict:
        """The set's metadata (sweep label and scale, description): from run.json if recorded there, else
        from the set rebuilt with the run's options; empty when the set is not known to this installation."""
        if name not in self._set_meta:
            entry = (self.meta.get("sets") or {}).get(name)
            meta = dict(entry.get("meta", {})) if isinstance(entry, dict) else {}
            if not meta:
                pset = self.problem_set(name)
                meta = dict(pset.meta) if pset is not None else {}
            self._set_meta[name] = meta
        return self._set_meta[name]

    def problem_set(self, name: str):
        """The set rebuilt with the run's options (sets are deterministic), or None if it cannot be built."""
        if name not in self._sets:
            from ldbench import problems
            try:
                self._sets[name] = problems.get_set(name, **self.set_options(name))
            except Exception:  # noqa: BLE001 - a set from a plugin or an older version
                self._sets[name] = None
        return self._sets[name]

    def method_info(self, key: str) -> dict:
        """The run's record of a method configuration (settings, solver versions, capabilities)."""
        for record in self.meta.get("plan", []) or []:
            if record.get("key") == key:
                return record
        methods = self.meta.get("methods")
        if isinstance(methods, dict) and isinstance(methods.get(key), dict):
            return methods[key]
        return {}


def _configured_sets(meta: dict) -> list[str]:
    config = meta.get("config", {})
    sets = config.get("sets", []) if isinstance(config, dict) else []
    names = [s["name"] if isinstance(s, dict) else str(s) for s in sets] if isinstance(sets, list) else []
    if not names and isinstance(meta.get("sets"), dict):
        names = list(meta["sets"])
    return names


def _empty_solutions() -> pd.DataFrame:
    from ldbench.bench.run import results

    dtypes = {"str": object, "int64": "int64", "float64": "float64", "bool": bool}
    return pd.DataFrame({c: pd.Series(dtype=dtypes[k]) for c, k in results.SOLUTION_COLUMNS.items()})


def report_columns() -> list[str]:
    """The solution columns the report reads: all but the messages, parameters, iterations and eps (the
    bulk of a large run's bytes, which no section shows)."""
    from ldbench.bench.run import results

    return [c for c in results.SOLUTION_COLUMNS
            if c not in ("message", "params", "iterations") and not c.startswith("eps")]


COMPARE_COLUMNS = ["set", "method_key", "method_hash", "instance", "status", "within_limits", "honest", "residual",
                   "utilisation", "ns_force", "ns_torque", "vs_force", "vs_torque", "share1", "ref_gap", "solve_us",
                   "solve_us_p95", "batch_ns"]


def load_run(run_dir, columns: list[str] | None = None) -> RunData:
    """Read a results directory written by ``ldbench run`` (``bench.results.load``, only ``columns`` of the
    solutions, default ``report_columns()``) and, when present, the closed-loop runs of ``ldbench simulate``
    in it; raise ``ConfigError`` naming the directory when it is neither or holds nothing to report."""
    from ldbench.bench.run import results
    from ldbench.bench.sim import runner

    directory = Path(run_dir)
    if not directory.is_dir():
        raise ConfigError(f"results: {str(directory)!r} is not a directory")
    results.RunDirectory(directory).check_chunks_dir()
    simulation = runner.load_simulation(directory)
    simulation_meta = runner.SimulationDirectory(directory).read_meta() if simulation is not None else {}
    has_run = (directory / results.SOLUTIONS_FILE).is_file() or bool(results.RunDirectory(directory).chunk_files("solutions"))
    if not has_run:
        if simulation is None:
            raise ConfigError(f"results: {str(directory)!r} has no {results.SOLUTIONS_FILE} and no "
                              f"{runner.SIMULATION_FILE}; the rule is a directory written by `ldbench run` or "
                              f"`ldbench simulate`")
        if simulation.empty:
            raise ConfigError(f"results: {str(directory)!r} has no closed-loop rows; nothing to report")
        return RunData(directory, simulation_meta, _empty_solutions(), simulation=simulation,
                       simulation_meta=simulation_meta)
    res = results.load(directory, columns=columns or report_columns())
    if res.solutions.empty:
        raise ConfigError(f"results: {str(directory)!r} has no solution rows; nothing to report")
    samples = res.timing_samples if len(res.timing_samples) else None
    return RunData(directory, res.run, res.solutions, res.timings, res.invariance, samples, simulation,
                   simulation_meta, res.damaged)
