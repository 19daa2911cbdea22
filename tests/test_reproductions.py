"""The reproductions table (validation/reproductions.py): schema, honesty, determinism.

The committed result files in validation/ are the inputs; nothing here starts an engine.
"""

from __future__ import annotations

import copy
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from granflow.validation import reproductions as rep

VALIDATION = Path(rep.__file__).parent


@pytest.fixture(scope="module")
def table():
    return rep.build_table(VALIDATION)


def test_every_required_row_and_field_is_present(table):
    ids = [r["id"] for r in table["rows"]]
    for rid in rep.REQUIRED_IDS:
        assert rid in ids, rid
    for r in table["rows"]:
        for f in rep.FIELDS:
            assert f in r, (r["id"], f)
        assert r["status"] in rep.STATUSES
        assert set(rep.SCALE_KEYS) <= set(r["scale"])
        assert {"value", "error"} <= set(r["thesis"])
        if r["id"].startswith("open_"):
            assert "heap_depth_over_h" in r
        if r["id"].startswith("avalanche_"):
            assert isinstance(r["runout_capped"], bool)
    assert rep.check_table(table) == []


def test_no_reproduced_row_lies_outside_the_combined_error(table):
    # The rule itself, recomputed here rather than through check_table.
    for r in table["rows"]:
        if r["status"] != "reproduced":
            assert r["why"] and r["next_check"], r["id"]
            continue
        th, m, e = r["thesis"], r["measured"], r["error"] or 0.0
        if th.get("sign") is not None:
            assert m * th["sign"] > e, r["id"]
        else:
            comb = ((th["error"] or 0.0) ** 2 + e**2) ** 0.5
            assert abs(m - th["value"]) <= comb, r["id"]
        assert not r.get("runout_capped"), r["id"]


def test_known_disagreements_are_not_marked_reproduced(table):
    by = {r["id"]: r for r in table["rows"]}
    # The open channel's φ counts as reproduced only from a window the analysis accepted
    # (heap ≥ 2h deep, V_surface within 5 %); Q_per/Q (1.29 against 1.044 ± 0.072) is not.
    phi = by["open_phi_W5_Q9000"]
    if phi["status"] == "reproduced":
        assert "window accepted" in phi["why"] and phi["heap_depth_over_h"] >= 2 - 1e-9
    assert by["open_Qper_over_Q"]["status"] == "not reproduced"
    # The refuted cause (the time step) is never offered as the explanation.
    why = by["periodic_Q_W5_59deg"]["why"]
    assert "Not the time step" in why or "dt" not in why
    assert by["mu_eff_mu0"]["status"] == "not reproduced"


def test_check_catches_a_dishonest_row(table):
    t = copy.deepcopy(table)
    r = next(r for r in t["rows"] if r["id"] == "mu_eff_mu0")  # 0.027 against 0.27
    r["status"] = "reproduced"
    assert any("combined error" in p for p in rep.check_table(t))
    del t["rows"][0]["why"]
    assert any("missing field 'why'" in p for p in rep.check_table(t))
    t["rows"] = [x for x in t["rows"] if x["id"] != "newton_c"]
    assert "missing row 'newton_c'" in rep.check_table(t)
    bad = copy.deepcopy(table)
    bad["rows"][1]["status"] = "almost"
    assert any("status 'almost'" in p for p in rep.check_table(bad))


def test_table_is_regenerated_deterministically(tmp_path):
    for p in VALIDATION.glob("*.json"):
        if p.name != "reproductions.json":
            shutil.copy(p, tmp_path / p.name)
    a, problems = rep.write_table(tmp_path)
    first = a.read_bytes(), a.with_suffix(".md").read_bytes()
    b, _ = rep.write_table(tmp_path)
    assert (b.read_bytes(), b.with_suffix(".md").read_bytes()) == first
    assert problems == []
    # The committed table is what the committed inputs give.
    committed = VALIDATION / "reproductions.json"
    if committed.exists():
        assert json.loads(committed.read_text()) == json.loads(first[0]), \
            "validation/reproductions.json is stale: run `make reproduce`"


def test_area_rows_are_merged_and_foreign_rows_skipped(tmp_path):
    shutil.copy(VALIDATION / "newton_column.json", tmp_path)
    row = {f: None for f in rep.FIELDS}
    row.update(id="drum_seg_band_count", status="partly", why="small drum", next_check="longer drum",
               thesis={"value": 3.0, "error": None}, scale={k: None for k in rep.SCALE_KEYS})
    (tmp_path / "drum.json").write_text(json.dumps({"rows": [row, {"N": 3}]}))
    t = rep.build_table(tmp_path)
    ids = [r["id"] for r in t["rows"]]
    assert "drum_seg_band_count" in ids
    assert any("drum.json" in s for s in t["skipped"])
    # A merged row marked reproduced against its own numbers is shown as partly, and said so.
    liar = dict(row, id="drum_liar", status="reproduced", measured=5.0, error=0.1,
                thesis={"value": 3.0, "error": 0.5})
    (tmp_path / "rheology.json").write_text(json.dumps({"rows": [liar]}))
    t = rep.build_table(tmp_path)
    shown = next(r for r in t["rows"] if r["id"] == "drum_liar")
    assert shown["status"] == "partly" and "rheology.json" in shown["why"]
    assert any("drum_liar" in n for n in t["merge_notes"])
    assert rep.check_table(t) == []
    # Missing inputs give honest "not reproduced" rows, never a crash.
    missing = next(r for r in t["rows"] if r["id"] == "open_phi_W5_Q9000")
    assert missing["status"] == "not reproduced" and "missing" in missing["why"]


THESIS_SCALE = VALIDATION.parent / "sweeps" / "thesis-scale"


@pytest.mark.parametrize("path", sorted(THESIS_SCALE.glob("*.toml")), ids=lambda p: p.name)
def test_thesis_scale_sweeps_parse_and_plan(path):
    from granflow.campaign import sweep

    s = sweep.load_sweep(path)
    pts = sweep.plan(s)  # every point resolved and its deck rendered (nothing written)
    assert pts
    if path.name.startswith("drum-"):
        return  # the drum's own files
    assert "CPU-h" in s.text, "each file states its CPU-hour estimate"


# --- the set-up checks of the reproductions (pure parts) --------------------------------------------

def test_open_window_acceptance_refuses_a_flow_on_the_base():
    from granflow.postproc.ssh_open import window_acceptance

    d = 0.008
    # The record of validation/ssh_open.json: H = 28.8, 22.7, 17.5 d over h = 16.3, 15.1,
    # 15.3 d, V_surface 1.47 → 1.98 m/s: heap 0.14 h deep at the outlet end, +30 % in V_surface.
    a = window_acceptance(np.array([28.81, 22.67, 17.54]) * d, np.array([16.25, 15.13, 15.32]) * d,
                          [1.472, 1.769, 1.981], nu_heap_measured=True, d=d)
    assert not a["accepted"] and len(a["refused_because"]) == 2
    assert a["heap_depth_over_h"] == pytest.approx((17.54 - 15.32) / 15.32)
    assert a["v_surface_variation"] == pytest.approx((1.981 - 1.472) / np.mean([1.472, 1.769, 1.981]))
    # A heap 2.5 h deep everywhere, V_surface within 2 %: accepted.
    ok = window_acceptance(np.array([56.0, 55.0, 54.0]) * d, np.array([16.0, 15.7, 15.4]) * d,
                           [1.50, 1.51, 1.52], nu_heap_measured=True, d=d)
    assert ok["accepted"] and ok["refused_because"] == []
    # ν_heap not measured: refused, and said so.
    no_nu = window_acceptance(np.array([56.0]) * d, np.array([16.0]) * d, [1.5],
                              nu_heap_measured=False, d=d)
    assert not no_nu["accepted"] and "nu_heap" in no_nu["refused_because"][0]


def test_bottom_row_tells_hollows_from_crests():
    from granflow.postproc.supported_periodic import _bottom_record, bottom_row

    d, L = 0.004, 25 * 0.004
    p = L / 20  # the recipe's base: round(L / 1.25 d) = 20 grains at (i + 1/2) p, y = 0
    i = np.arange(20)
    hollow_y = np.sqrt(d**2 - (p / 2) ** 2)  # 0.78 d for a grain of diameter d
    hol = bottom_row(i * p, np.full(20, hollow_y), np.full(20, d / 2), d=d, L=L)
    cre = bottom_row((i + 0.5) * p, np.full(20, d), np.full(20, d / 2), d=d, L=L)
    rh, rc = _bottom_record([hol]), _bottom_record([cre])
    assert rh["fraction_in_hollows"] == 1.0 and rh["height_median_d"] == pytest.approx(0.780, abs=1e-3)
    assert rc["fraction_on_crests"] == 1.0 and rc["height_median_d"] == pytest.approx(1.0)
    assert rh["phase_to_crest_median"] == pytest.approx(0.5) and rc["phase_to_crest_median"] == pytest.approx(0.0)
    # A grain higher up (the second row) is not in the bottom row.
    assert bottom_row([0.0], [2 * d], [d / 2], d=d, L=L).height.size == 0


@pytest.mark.parametrize("nx_max,nb", [(20, 20), (81, 80), (204, 200), (40, 40), (8, 8)])
def test_supported_start_is_incommensurate_with_the_base(nx_max, nb):
    import math

    from granflow.decks.recipes import incommensurate_columns

    nx = incommensurate_columns(nx_max, nb)
    assert 1 <= nx <= nx_max
    q = nx // math.gcd(nb, nx)
    step = (nb / nx) % 1.0
    # At least 5 distinct phases, neighbours ≥ a quarter pitch apart in phase.
    assert q >= 5 and 0.25 <= step <= 0.75
    if (nx_max, nb) == (20, 20):
        assert nx == 14  # L = 25 d: 14 columns (1.79 d) over 20 base grains, not 20 over 20


@pytest.mark.parametrize("module", sorted(p.stem for p in VALIDATION.glob("*.py") if p.stem != "__init__"))
def test_every_reproduction_script_imports(module):
    # `make reproduce-*` runs these scripts; a stale import (a renamed analysis module) would
    # only show hours into a reproduction, so import each one here.
    import importlib

    importlib.import_module(f"granflow.validation.{module}")


def test_deep_heap_region_is_the_longest_run_of_deep_windows():
    from granflow.validation import reproduce_open_heap as roh

    rec = {"uniform_region_d": [10.0, 70.0], "flowing_layer": {"x_d": [0] * 6},
           "window_acceptance": {"heap_depth_over_h_by_window": [2.5, 1.9, 2.2, 2.1, 2.0, 1.0]}}
    assert roh.deep_heap_region(rec) == pytest.approx((30.0, 60.0))  # windows 3-5 of 10 d each
    rec["window_acceptance"]["heap_depth_over_h_by_window"] = [1.0] * 6
    assert roh.deep_heap_region(rec) is None


def test_phi_of_length_is_a_line_in_inverse_length():
    from granflow.validation import reproduce_open_heap as roh

    def chan(L, phi):
        return {"L_d": L, "record": {"phi": {"phi1": phi, "phi2": phi, "phi3": phi},
                                     "errors": {"phi1_err_block": 0.1}}}
    # phi = 59 + 600/L: 64 at 120 d, 62 at 200 d; at 500 d 60.2, at infinity 59
    out = roh.phi_of_length([chan(120.0, 64.0), chan(200.0, 62.0)], 500.0)
    assert out["phi_inf"] == pytest.approx(59.0) and out["phi_at_target"] == pytest.approx(60.2)
    # two points: the extrapolation's error propagates both runs' errors (a lever beyond 1)
    assert out["phi_at_target_err"] > 0.1


def test_established_region_starts_where_the_surface_speed_has_settled():
    from granflow.validation import reproduce_open_heap as roh

    rec = {"uniform_region_d": [10.0, 110.0],
           "flowing_layer": {"v_surface_m_per_s": [1.4, 1.6, 1.75, 1.85, 1.88, 1.9, 1.89, 1.91, 1.9, 1.9]}}
    assert roh.established_region(rec, 10) == pytest.approx((50.0, 110.0))  # 1.85 is 2.6 % off, 1.88 1.1 %
    rec["flowing_layer"]["v_surface_m_per_s"] = [1.0] * 9 + [2.0]
    assert roh.established_region(rec, 10) is None
