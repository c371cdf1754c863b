"""Sweep files: every refusal names the key; the points and their draws follow the seeding rule."""
from __future__ import annotations

from pathlib import Path

import pytest

from helpers import write_spec
from maglev.errors import UsageError
from maglev.sweeps import spec as spec_module
from maglev.sweeps.spec import bundled_sweeps, load_sweep

BASE = "[sweep]\nduration = 1.0\n"


@pytest.mark.parametrize("text, says", [
    ("[sweeps]\n", "unknown table [sweeps]"),
    ("[sweep]\nduraton = 1\n", "[sweep] unknown key 'duraton'"),
    ("[sweep]\nseed = -1\n", "[sweep] seed = -1"),
    ("[sweep]\ncontrollers = [\"pid\"]\n", "unknown controller 'pid'"),
    ("[sweep]\ncases = [3]\n", "[sweep] cases: 3 is not a case"),
    ("[sweep]\ndt = 0\n", "[sweep] dt = 0"),
    ("[sweep]\ndt = [0.001, 0.001]\n", "a value is repeated"),
    ("[sweep]\nduration = \"long\"\n", "[sweep] duration = 'long'"),
    ("[sweep]\nduration = 1e9\n", "[sweep] duration = 1000000000.0"),
    ("[sweep]\nduration = 0.0005\ndt = 0.001\n", "shorter than one period"),
    ("[sweep]\nseeds = 0\n", "[sweep] seeds = 0"),
    ("[sweep]\nseeds = [1, -2]\n", "[sweep] seeds: -2"),
    ("[sweep]\ndraws = 4\n", "draws = 4: nothing in the file is random"),
    ("[sweep]\ndisturbance_scale = -1\n", "disturbance_scale: -1"),
    ("[sweep]\nestimators = [\"svf:-3\"]\n", "[sweep] estimators"),
    ("[sweep]\nrig = \"no-such-rig\"\n", "[sweep] rig"),
    ("[sweep]\ngains = \"none.toml\"\n", "[sweep] gains"),
    ("[perturb]\nweight = { pct = 5 }\n", "[perturb] unknown key 'weight'"),
    ("[perturb]\nmass = 5\n", "perturb.mass = 5: must be a table"),
    ("[perturb]\nmass = { pct = 100 }\n", "perturb.mass.pct = 100"),
    ("[perturb]\nmass = { pct = 5, dist = \"cauchy\" }\n", "perturb.mass.dist = 'cauchy'"),
    ("[perturb]\nmass = { uniform = [0.01, 0.03] }\n", "perturb.mass: unknown key 'uniform'"),
    ("[perturb]\nmass = { pct = 80, dist = \"normal\" }\n[sweep]\ndraws = 40\n", "perturb.mass at draw 0 (point 0) make an impossible rig: [plant]"),
    ("[gains.pid]\nkp = 1\n", "[gains.pid]: unknown controller"),
    ("[sweep]\ncontrollers = [\"proposed\"]\n[gains.nftsmc1]\nnu = 1\n", "nftsmc1 is not in [sweep] controllers"),
    ("[gains.proposed]\nalpha22 = 1\n", "[gains.proposed] unknown key 'alpha22'"),
    ("[gains.proposed]\nomega1 = [0.5, 1.5]\n", "gains.proposed.omega1"),
    ("[gains.proposed]\nk0 = { uniform = [1.0, 0.5] }\n", "gains.proposed.k0.uniform"),
    ("[gains.proposed]\nk0 = { uniform = [-1.0, 0.5] }\n", "violates the condition k0 > 0"),
    ("[gains.proposed]\nobserver_form = { pct = 5 }\n", "observer_form is not a number"),
])
def test_a_bad_file_is_refused_naming_the_key(tmp_path, text, says):
    with pytest.raises(UsageError) as exc:
        load_sweep(write_spec(tmp_path, text))
    msg = str(exc.value)
    assert msg.startswith(f"sweep file {tmp_path / 'small.toml'}: ") and says in msg, msg
    assert "\n" not in msg


def test_a_missing_file_or_name_is_refused():
    with pytest.raises(UsageError, match="no such bundled sweep; bundled sweeps: bench, gaingrid, montecarlo, smoke"):
        load_sweep("no-such-sweep")


def test_the_bundled_sweeps_load_with_the_sizes_they_promise():
    assert bundled_sweeps() == ["bench", "gaingrid", "montecarlo", "smoke"]
    mc = load_sweep("montecarlo")
    assert len(mc.points) == 200 and mc.controllers == ("proposed", "nftsmc1", "nftsmc2")
    assert {p["case"] for p in mc.points} == {1} and {p["seed"] for p in mc.points} == set(range(10))
    assert len({p["rig"]["plant"]["mass"] for p in mc.points}) == 20
    smoke = load_sweep("smoke")
    assert len(smoke.points) <= 12 and {p["duration"] for p in smoke.points} <= {5.0}
    assert len(load_sweep("gaingrid").points) == 54


def test_a_bundled_sweep_is_package_data_found_from_any_working_directory(tmp_path, monkeypatch):
    here = load_sweep("smoke")
    monkeypatch.chdir(tmp_path)
    there = load_sweep("smoke")
    assert there.path.is_absolute() and there.path.parent.name == "specs"
    assert there.path.parent.parent == Path(spec_module.__file__).parent
    assert there.digest == here.digest


def test_points_are_the_product_in_the_documented_order(tmp_path):
    s = load_sweep(write_spec(tmp_path, BASE + "cases = [1, 2]\nseeds = [3, 4]\n[gains.nftsmc1]\nnu = [0.1, 0.2]\n"))
    order = [(p["case"], p["gains"]["nftsmc1"]["nu"], p["seed"]) for p in s.points]
    assert order == [(c, nu, seed) for c in (1, 2) for nu in (0.1, 0.2) for seed in (3, 4)]
    assert [p["index"] for p in s.points] == list(range(8))
    assert s.axes == ("case", "seed", "gain.nftsmc1.nu")


def test_a_draw_is_one_plant_under_every_noise_seed_and_grid_value(tmp_path):
    s = load_sweep(write_spec(tmp_path, BASE + "seeds = 3\ndraws = 2\ndisturbance_scale = [0.5, 1.0]\n"
                              "[perturb]\nmass = { pct = 10 }\n"))
    for d in (0, 1):
        masses = {p["rig"]["plant"]["mass"] for p in s.points if p["draw"] == d}
        assert len(masses) == 1
    assert len({p["rig"]["plant"]["mass"] for p in s.points}) == 2


def test_a_draw_depends_on_the_seed_the_draw_and_its_own_name_only(tmp_path):
    one = load_sweep(write_spec(tmp_path, BASE + "draws = 3\n[perturb]\nmass = { pct = 10 }\n", "a.toml"))
    more = load_sweep(write_spec(tmp_path, BASE + "draws = 3\nseeds = 2\ncases = [1, 2]\n[perturb]\n"
                                 "noise = { pct = 10 }\nmass = { pct = 10 }\n", "b.toml"))
    other = load_sweep(write_spec(tmp_path, BASE + "seed = 1\ndraws = 3\n[perturb]\nmass = { pct = 10 }\n", "c.toml"))

    def masses(s):
        return [next(p["rig"]["plant"]["mass"] for p in s.points if p["draw"] == d) for d in range(3)]
    assert masses(one) == masses(more)            # other keys, seeds and cases leave mass's draws alone
    assert masses(one) != masses(other)           # the sweep seed changes them
    assert load_sweep(one.path).digest == one.digest


def test_mass_moves_gamma_as_gamma_is_sigma_k2_over_m(tmp_path):
    s = load_sweep(write_spec(tmp_path, BASE + "draws = 4\n[perturb]\nmass = { pct = 10 }\n"))
    for p in s.points:
        plant = p["rig"]["plant"]
        assert plant["gamma"] == pytest.approx(1.34557e-3 * 0.02 / plant["mass"], rel=1e-15)
        assert 0.018 <= plant["mass"] <= 0.022


def test_normal_draws_spread_by_pct(tmp_path):
    s = load_sweep(write_spec(tmp_path, BASE + "draws = 400\n[perturb]\nnoise = { pct = 10, dist = \"normal\" }\n"))
    import numpy as np
    x = np.array([p["rig"]["sensor"]["noise_v"] for p in s.points]) / 2e-3 - 1.0
    assert abs(x.mean()) < 0.02 and 0.08 < x.std() < 0.12 and abs(x).max() > 0.2   # a normal, not a uniform
