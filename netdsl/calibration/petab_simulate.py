"""``netdsl simulate PROBLEM.yaml --out DIR``: a PEtab problem at its nominal parameters.

DIR/simulations.tsv is PEtab's simulation table (the measurement table with ``measurement``
renamed ``simulation``); DIR/result.yaml holds chi2 and llh as ``petab.v1.calculate_chi2``
and ``petab.v1.calculate_llh`` give them from that table (what PEtab's test suite checks).
"""

from __future__ import annotations

from pathlib import Path


def simulate_problem(path, out) -> dict:
    """{"chi2", "llh"} of the problem at ``path`` at its nominal parameters; writes
    out/simulations.tsv and out/result.yaml (each atomically)."""
    import petab.v1 as petab
    import yaml

    from netdsl.calibration.petab_objective import PetabObjective
    from netdsl.calibration.petab_problem import quiet
    from netdsl.output.writers import atomic_write_text, prepare_folder

    objective = PetabObjective(path)
    table = objective.simulation_table(objective.estimated.nominal).drop(
        columns="measurement")
    pp = objective.problem.petab
    with quiet():
        result = {
            "chi2": float(petab.calculate_chi2(pp.measurement_df, table, pp.observable_df,
                                               pp.parameter_df)),
            "llh": float(petab.calculate_llh(pp.measurement_df, table, pp.observable_df,
                                             pp.parameter_df)),
        }
    folder = prepare_folder(out)
    atomic_write_text(Path(folder) / "simulations.tsv", table.to_csv(sep="\t", index=False))
    atomic_write_text(Path(folder) / "result.yaml", yaml.safe_dump(result, sort_keys=False))
    return result
