"""The results store without running sessions: re-opening, refusals, a row kept once."""

import pandas as pd
import pytest

from spmctl.errors import ConfigError
from spmctl.sweep import ResultStore, plan_sweep, read_results, spec_from_dict

SPEC = {"name": "s", "seed": 1, "builds": 2, "trials": ["YT"], "modes": ["external-closed"],
        "firmwares": ["spmctl"]}


def _row(key, p95):
    return {"key": key, "point": 0, "build": 0, "seed": 1, "firmware": "spmctl",
            "loop": "closed", "trial": "YT", "mode": "external-closed", "status": "ok",
            "outcome": "completed", "message": "", "geodesic_p95": p95}


def test_store_reopen_refusals_and_exact_floats(tmp_path):
    plan = plan_sweep(spec_from_dict(SPEC))
    keys = plan.row_keys
    ResultStore(tmp_path, plan).close()
    # a sweep that wrote nothing yet (e.g. its scheduler was unreachable) may start again
    with ResultStore(tmp_path, plan) as store:
        assert store.add_rows([_row(keys[0], 0.1 + 0.2)]) == 1
        assert store.add_rows([_row(keys[0], 9.0)]) == 0          # kept once
        assert len(store.pending_sessions()) == len(plan.sessions) - 1
    with pytest.raises(ConfigError, match="--resume"):
        ResultStore(tmp_path, plan)
    with ResultStore(tmp_path, plan, resume=True) as store:
        assert store.done == {keys[0]}
    table = read_results(tmp_path, plan)
    assert table.geodesic_p95.tolist() == [0.1 + 0.2]               # bit for bit
    assert table.message.tolist() == [""]
    with pytest.raises(ConfigError, match="different sweep"):
        ResultStore(tmp_path, plan_sweep(spec_from_dict({**SPEC, "builds": 3})), resume=True)


def test_parquet_copy_follows_the_journal_through_a_resume(tmp_path):
    plan = plan_sweep(spec_from_dict(SPEC))
    keys = plan.row_keys
    with ResultStore(tmp_path, plan, parquet=True) as store:
        store.add_rows([_row(keys[0], 0.1 + 0.2)])
    assert read_results(tmp_path, plan, parquet=True).key.tolist() == [keys[0]]
    with ResultStore(tmp_path, plan, resume=True) as store:  # --resume without --parquet
        store.add_rows([_row(keys[1], 1e-300)])
    table = read_results(tmp_path, plan, parquet=True)
    assert table.key.tolist() == keys[:2] and table.geodesic_p95.tolist() == [0.1 + 0.2, 1e-300]
    pd.testing.assert_frame_equal(table, read_results(tmp_path, plan))
