"""The evaluation harness: oracle = 100, random = chance, files, sweeps, selection, errors."""

from __future__ import annotations

import csv
import json
import math
import shutil

import numpy as np
import pytest
import torch
from PIL import Image
from scipy.spatial.transform import Rotation
from tiny_run import untrained_run

from quacamfm.cli.main import main
from quacamfm.data.datasets import build_dataset, parse_dataset_spec
from quacamfm.data.synthetic.generate import generate_dataset
from quacamfm.evaluation import metrics
from quacamfm.evaluation.report import load_results, merge_results
from quacamfm.evaluation.runner import (
    parse_frames,
    run_eval,
    select_best_hypothesis,
)
from quacamfm.evaluation.sweeps import expand_sweep, parse_sweep, run_sweep
from quacamfm.inference.model_predictor import ModelPredictor
from quacamfm.inference.predictor import Prediction, Predictor
from quacamfm.methods import CATALOG, MethodSpec, build_predictor, parse_method_spec
from quacamfm.methods.reference import OraclePredictor

PD_KEYS = ["RRA@5", "RRA@15", "RRA@30", "RTA@5", "RTA@15", "RTA@30", "AUC@30"]
RP_KEYS = ["RotAcc@15", "CamCentreAcc@0.1"]


@pytest.fixture(scope="module", autouse=True)
def _one_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture(scope="module")
def synth(tmp_path_factory):
    root = tmp_path_factory.mktemp("synth") / "data"
    generate_dataset(root, preset="tiny", seed=0, progress=False)
    meta = json.loads((root / "synth_meta.json").read_text())
    return root, meta


@pytest.fixture(scope="module")
def tiny_run(synth, tmp_path_factory):
    """A real tiny QuacamFM run trained for a few steps (accuracy is irrelevant here)."""
    from quacamfm.training import apply_overrides, get_preset, train

    out = tmp_path_factory.mktemp("run") / "tiny"
    cfg = apply_overrides(get_preset("tiny"), {
        "data.root": str(synth[0]), "out_dir": str(out),
        "feature_cache_dir": str(out.parent / "cache")})
    train(cfg)
    return out


def _uniform_items(num_items, n, seed, categories=("a", "b")):
    """Items with independent uniform rotations and Gaussian translations (no images)."""
    rng = np.random.default_rng(seed)
    items = []
    for i in range(num_items):
        R = Rotation.random(n, random_state=rng).as_matrix()
        t = rng.normal(size=(n, 3))
        items.append({"R_cam_from_world": torch.tensor(R, dtype=torch.float32),
                      "t_cam_from_world": torch.tensor(t, dtype=torch.float32),
                      "category": categories[i % len(categories)], "sequence": f"s{i}"})
    return items


# ---------------------------------------------------------------- oracle on synthetic data
def test_oracle_scores_100_on_synthetic_all_files_written(synth, tmp_path):
    root, meta = synth
    cats = sorted(meta["seen_categories"] + meta["unseen_categories"])
    out = tmp_path / "ev"
    res = run_eval(["oracle", "random"], f"synthetic:{root}:all", num_frames="3:4",
                   num_hypotheses=2, out_dir=out)
    oracle_rows = [r for r in res["results"] if r["method"] == "oracle"]
    # 2 frame counts x 2 selections x 2 protocols
    assert len(oracle_rows) == 8
    for r in oracle_rows:
        keys = PD_KEYS if r["protocol"] == "posediffusion" else RP_KEYS
        assert sorted(r["per_category"]) == cats
        for k in keys:
            assert r["mean"][k] == 100.0, (r["num_frames"], r["selection"], k)
            for cat in cats:
                assert r["per_category"][cat][k] == 100.0
        if r["protocol"] == "posediffusion":
            n = r["num_frames"]
            for cat in cats:
                pc = r["per_category"][cat]
                assert pc["num_pairs"] == pc["num_samples"] * n * (n - 1) // 2
    # the random rows are far from 100
    rnd = [r for r in res["results"] if r["method"] == "random" and r["selection"] == "first"
           and r["protocol"] == "posediffusion"]
    assert all(r["mean"]["RRA@15"] < 50 for r in rnd)

    # files: json, csv (one row per method x N x selection x protocol x (category | mean))
    js = json.loads((out / "metrics.json").read_text())
    assert js["results"] == res["results"]
    with open(out / "metrics.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 2 * 2 * 2 * 2 * (len(cats) + 1)
    mean_rows = [r for r in rows if r["method"] == "oracle" and r["category"] == "mean"
                 and r["protocol"] == "posediffusion"]
    assert len(mean_rows) == 4 and all(float(r["AUC@30"]) == 100.0 for r in mean_rows)
    md = (out / "tables.md").read_text()
    assert "| Method | RRA@15 | RTA@15 | AUC@30 |" in md
    assert "| oracle | 100.0 | 100.0 | 100.0 |" in md
    assert "ORACLE selection" in md and "### synth_ball" in md
    plots = res["files"]["plots"]
    assert len(plots) == len(PD_KEYS) + len(RP_KEYS)
    for p in plots:
        with Image.open(p) as im:
            assert im.format == "PNG" and im.size[0] > 100 and im.size[1] > 100


def test_same_items_and_seeds_for_every_method(synth):
    root, _ = synth
    spec = f"synthetic:{root}:seen"
    a = run_eval(["random", "oracle"], spec, num_frames=3, protocols=("posediffusion",))
    b = run_eval(["oracle", "other=random"], spec, num_frames=3, protocols=("posediffusion",))
    seq = {m: [s["sequence"] for s in a["samples"] if s["method"] == m] for m in ("random",
                                                                               "oracle")}
    assert seq["random"] == seq["oracle"] and len(seq["random"]) > 0
    # the random predictor's draws do not depend on method order or label
    ra = [s["mean_rot_err_deg_first"] for s in a["samples"] if s["method"] == "random"]
    rb = [s["mean_rot_err_deg_first"] for s in b["samples"] if s["method"] == "other"]
    assert ra == rb
    # per-item RRA@15 / RTA@15: the oracle's are 100; every item has the same N, so their mean
    # per category is the table's pooled figure
    assert all(s["rra15_first"] == s["rta15_first"] == 100.0 for s in a["samples"]
               if s["method"] == "oracle")
    row = next(r for r in a["results"] if r["method"] == "random")
    for cat, table in row["per_category"].items():
        items = [s for s in a["samples"] if s["method"] == "random" and s["category"] == cat]
        for key, sk in (("RRA@15", "rra15_first"), ("RTA@15", "rta15_first")):
            assert np.mean([s[sk] for s in items]) == pytest.approx(table[key], abs=1e-9)


# ---------------------------------------------------------------- chance level
def test_chance_values_by_monte_carlo():
    """The chance formulas against an independent Monte Carlo (scipy rotations)."""
    rng = np.random.default_rng(1)
    m = 200_000
    ang = Rotation.random(m, random_state=rng).magnitude()  # uniform relative rotations
    u = rng.normal(size=(m, 3))
    v = rng.normal(size=(m, 3))
    cosang = np.abs((u * v).sum(1)) / np.linalg.norm(u, axis=1) / np.linalg.norm(v, axis=1)
    trans = np.degrees(np.arccos(np.clip(cosang, 0, 1)))  # folded into [0, 90]
    rot = np.degrees(ang)
    for k in (15, 30):
        a = math.radians(k)
        assert 100 * np.mean(rot < k) == pytest.approx(100 * (a - math.sin(a)) / math.pi,
                                                       abs=0.06)
        assert 100 * np.mean(trans < k) == pytest.approx(100 * (1 - math.cos(a)), abs=0.2)
    assert metrics.chance_rra(15) == pytest.approx(0.0949, abs=1e-3)  # % (not 0.2 %)
    assert metrics.chance_rta(15) == pytest.approx(3.407, abs=1e-3)
    assert metrics.auc(rot, trans) == pytest.approx(metrics.chance_auc(30), abs=0.02)
    assert metrics.chance_auc(30) < 1.0


def test_random_predictor_is_at_chance_level():
    items = _uniform_items(300, 10, seed=3)
    res = run_eval("random", items, num_frames=10, protocols=("posediffusion",))
    (row,) = [r for r in res["results"] if r["selection"] == "first"]
    mean = row["mean"]
    assert row["num_samples"] == 300 and sorted(row["per_category"]) == ["a", "b"]
    # 13500 pairs; tolerances are > 4 standard deviations of the pooled estimate
    assert mean["RRA@15"] == pytest.approx(metrics.chance_rra(15), abs=0.15)
    assert mean["RRA@30"] == pytest.approx(metrics.chance_rra(30), abs=0.35)
    assert mean["RTA@15"] == pytest.approx(metrics.chance_rta(15), abs=1.0)
    assert mean["RTA@30"] == pytest.approx(metrics.chance_rta(30), abs=2.0)
    assert mean["AUC@30"] == pytest.approx(metrics.chance_auc(30), abs=0.3)


# ---------------------------------------------------------------- best of K
class _HalfRight(Predictor):
    """Hypothesis 0 is noise, hypothesis 1 is the ground truth."""

    name = "halfright"

    def predict(self, item, num_hypotheses, generator):
        R = item["R_cam_from_world"]
        t = item["t_cam_from_world"]
        n = R.shape[0]
        noise = torch.tensor(Rotation.random(n, random_state=7).as_matrix(), dtype=torch.float32)
        Rk = torch.stack([noise, R])
        tk = torch.stack([torch.randn(n, 3, generator=generator), t])
        return Prediction(Rk, tk, torch.ones(2, n, dtype=torch.bool))


def test_best_of_k_is_an_oracle_selection():
    items = _uniform_items(6, 5, seed=5)
    pred = _HalfRight()
    p = pred.predict(items[0], 2, torch.Generator().manual_seed(0))
    assert select_best_hypothesis(p, items[0]["R_cam_from_world"].double(),
                                  items[0]["t_cam_from_world"].double()) == 1
    res = run_eval(pred, items, num_frames=5, num_hypotheses=2)
    by = {(r["selection"], r["protocol"]): r["mean"] for r in res["results"]}
    assert by[("best_of_k_oracle", "posediffusion")]["AUC@30"] == 100.0
    assert by[("best_of_k_oracle", "relpose")]["RotAcc@15"] == 100.0
    assert by[("first", "posediffusion")]["RRA@15"] < 50.0
    assert all(s["best_index"] == 1 for s in res["samples"])


def test_k1_reports_first_only_and_max_sequences():
    res = run_eval("oracle", _uniform_items(2, 4, seed=0), num_frames=4, num_hypotheses=1)
    assert {r["selection"] for r in res["results"]} == {"first"}
    res = run_eval("oracle", _uniform_items(10, 4, seed=0), num_frames=4, max_sequences=3,
                   protocols=("posediffusion",))
    assert res["results"][0]["num_samples"] == 3
    assert [s["sequence"] for s in res["samples"]] == ["s0", "s1", "s2"]


# ---------------------------------------------------------------- real model, sweeps, CLI
def test_quacamfm_checkpoint_steps_sweep_and_cli(synth, tiny_run, tmp_path, capsys):
    root, _ = synth
    spec = f"synthetic:{root}:unseen"
    res = run_sweep([f"quacamfm:{tiny_run}", "oracle"], "steps=2,4", spec, num_frames=3,
                    num_hypotheses=2, seed=0, protocols=("posediffusion",))
    methods = list(res["methods"])
    assert methods == ["quacamfm:tiny [steps=2]", "quacamfm:tiny [steps=4]", "oracle"]
    assert [res["methods"][m].get("steps") for m in methods[:2]] == [2, 4]
    for r in res["results"]:
        for k in PD_KEYS:
            assert 0.0 <= r["mean"][k] <= 100.0
    t = [x for x in res["timing"] if x["method"].startswith("quacamfm")]
    assert all(x["backbone_s_mean"] > 0 and x["flow_s_mean"] > 0 for x in t)
    assert all(x["total_s_mean"] >= x["backbone_s_mean"] + x["flow_s_mean"] for x in t)

    # CLI: two runs, then merge them into one comparison table
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    assert main(["eval", "--method", f"quacamfm:{tiny_run}", "--data", spec, "--frames", "3",
                 "--steps", "3", "--solver", "heun", "--out", str(a), "--no-plots"]) == 0
    assert main(["eval", "--method", "oracle", "--data", spec, "--frames", "3",
                 "--out", str(b), "--no-plots"]) == 0
    capsys.readouterr()
    assert main(["eval", "report", str(a), str(b / "metrics.json"), "--out", str(c),
                 "--no-plots"]) == 0
    printed = capsys.readouterr().out
    assert "| quacamfm:tiny |" in printed and "| oracle | 100.0 | 100.0 | 100.0 |" in printed
    merged = load_results(c)
    assert {r["method"] for r in merged["results"]} == {"quacamfm:tiny", "oracle"}
    assert load_results(a)["config"]["solver"] == "heun"


def test_prior_scale_sweep_coinciding_hypotheses_and_cli(synth, tiny_run, tmp_path):
    """``prior_scale`` rows per flow model (the oracle once), recorded in the configs; at 0 the
    K hypotheses coincide and do not depend on the seed; a non-flow model ignores the run
    option but refuses it when asked directly."""
    root, _ = synth
    spec = f"synthetic:{root}:unseen"
    res = run_sweep([f"quacamfm:{tiny_run}", "oracle"], "prior_scale=0,1", spec, num_frames=3,
                    num_hypotheses=2, protocols=("posediffusion",))
    methods = list(res["methods"])
    assert methods == ["quacamfm:tiny [prior_scale=0.0]", "quacamfm:tiny [prior_scale=1.0]",
                       "oracle"]
    assert [res["methods"][m]["prior_scale"] for m in methods[:2]] == [0.0, 1.0]
    assert "prior_scale" not in res["methods"]["oracle"]

    item = build_dataset(spec, "test", 3, image_size=build_predictor(
        f"quacamfm:{tiny_run}").image_size)[0]
    zero = build_predictor(f"quacamfm:{tiny_run}", prior_scale=0.0)
    one = build_predictor(f"quacamfm:{tiny_run}")
    a = zero.predict(item, 3, torch.Generator().manual_seed(0))
    b = zero.predict(item, 3, torch.Generator().manual_seed(5))
    c = one.predict(item, 3, torch.Generator().manual_seed(0))
    assert torch.equal(a.R_cam_from_world[0], a.R_cam_from_world[2])  # K coincide at 0
    assert torch.allclose(a.R_cam_from_world, b.R_cam_from_world, atol=1e-6)  # no seed effect
    assert not torch.allclose(c.R_cam_from_world[0], c.R_cam_from_world[1], atol=1e-4)

    diff = untrained_run(tmp_path / "diffusion", method="diffusion")
    p = build_predictor(f"diffusion:{diff}", prior_scale=0.5)  # a run option it ignores
    assert "prior_scale" not in p.config and not p.has_prior_scale
    with pytest.raises(ValueError, match="prior scale 0.5 applies to the flow models"):
        ModelPredictor(p.model, prior_scale=0.5, name="D")
    with pytest.raises(ValueError, match="prior scale must be in"):
        run_eval(f"quacamfm:{tiny_run}", spec, num_frames=3, prior_scale=2.0)
    with pytest.raises(ValueError, match="prior_scale values must be numbers in"):
        parse_sweep("prior_scale=0,x")

    out = tmp_path / "cli"
    assert main(["eval", "--method", f"quacamfm:{tiny_run}", "--data", spec, "--frames", "3",
                 "--prior-scale", "0.25", "--out", str(out), "--no-plots"]) == 0
    got = load_results(out)
    assert got["config"]["prior_scale"] == 0.25
    assert got["methods"]["quacamfm:tiny"]["prior_scale"] == 0.25


def test_sweeps_apply_to_the_methods_that_honour_the_setting(tiny_run, tmp_path):
    """A sweep expands only the methods whose ``sweepable`` names the setting: the trunk
    baselines (steps fixed by the model) are evaluated once, not as relabelled copies of one
    result; wrappers pass the setting on to the flows inside them; a backbone sweep keeps the
    trunk baselines and wrappers once."""
    diff = untrained_run(tmp_path / "diffusion", method="diffusion")
    reg = untrained_run(tmp_path / "posereg", method="posereg")
    flow = build_predictor(f"quacamfm:{tiny_run}")
    assert flow.sweepable == {"steps", "solver", "prior_scale"}
    lerp = untrained_run(tmp_path / "lerp", rotation_path="lerp")
    assert build_predictor(f"quacamfm-lerp:{lerp}").sweepable == flow.sweepable
    assert build_predictor(f"diffusion:{diff}").sweepable == frozenset()
    assert build_predictor("oracle").sweepable == frozenset()
    tm = f"consensus:ensemble:quacamfm:{tiny_run}+mirrored:quacamfm:{tiny_run}"
    assert build_predictor(tm).sweepable == {"steps", "solver", "prior_scale"}
    assert build_predictor(f"ensemble:quacamfm:{tiny_run}+diffusion:{diff}").sweepable == set()
    methods = [f"quacamfm:{tiny_run}", f"diffusion:{diff}", f"posereg:{reg}", "oracle", tm]
    for sweep, key, values, labels in (
            ("steps=2,4", "steps", (2, 4), ("steps=2", "steps=4")),
            ("solver=euler,heun", "solver", ("euler", "heun"), ("solver=euler", "solver=heun")),
            ("prior_scale=0,1", "prior_scale", (0.0, 1.0),
             ("prior_scale=0.0", "prior_scale=1.0"))):
        preds = expand_sweep(methods, sweep)
        names = [p.name for p in preds]
        assert names[:2] == [f"quacamfm:tiny [{lab}]" for lab in labels]
        assert names[2:5] == ["diffusion:diffusion", "posereg:posereg", "oracle"]
        tm_name = build_predictor(tm).name
        assert names[5:] == [f"{tm_name} [{lab}]" for lab in labels]
        for p, v in zip(preds[5:], values):  # every flow inside the wrapper has the setting
            members = p.inner.members
            assert [getattr(members[0], key), getattr(members[1].inner, key)] == [v, v]
            assert p.config["inner"]["members"][0][key] == v
        assert [getattr(p, key) for p in preds[:2]] == list(values)
    base = build_predictor(tm)
    swept = base.with_setting("prior_scale", 0.5)
    assert base.inner.members[0].prior_scale == 1.0  # the original is left as it was
    assert swept.inner.members[0].model is base.inner.members[0].model  # weights shared
    with pytest.raises(ValueError, match="has no setting 'steps'"):
        build_predictor("oracle").with_setting("steps", 3)
    swept = expand_sweep([f"diffusion:{diff}", "oracle", tm], f"backbone={tiny_run}")
    assert [p.name for p in swept] == ["diffusion:diffusion", "oracle", base.name,
                                       f"quacamfm [backbone={tiny_run.name}]"]


def test_validation_split(synth, tmp_path):
    """``split="val"`` evaluates the validation sequences only (here one training sequence of
    a copy moved to val in its set lists); an empty val split is named in the error."""
    root, _ = synth
    with pytest.raises(ValueError, match=r"no val items .*\(the val split is empty\)"):
        run_eval("oracle", f"synthetic:{root}:seen", num_frames=3, split="val")
    with pytest.raises(ValueError, match="split must be 'test' or 'val'"):
        run_eval("oracle", f"synthetic:{root}:seen", num_frames=3, split="train")
    copy = tmp_path / "data"
    shutil.copytree(root, copy)
    moved = None
    for f in sorted((copy / "synth_mug" / "set_lists").glob("*.json")):
        lists = json.loads(f.read_text())
        moved = lists["train"][0][0]
        lists["val"] = [e for e in lists["train"] if e[0] == moved]
        lists["train"] = [e for e in lists["train"] if e[0] != moved]
        f.write_text(json.dumps(lists))
    res = run_eval("oracle", f"synthetic:{copy}:seen", num_frames=3, split="val",
                   protocols=("posediffusion",))
    assert res["config"]["split"] == "val"
    assert {s["sequence"] for s in res["samples"]} == {moved}
    test = run_eval("oracle", f"synthetic:{copy}:seen", num_frames=3,
                    protocols=("posediffusion",))
    assert moved not in {s["sequence"] for s in test["samples"]}
    out = tmp_path / "cli"
    assert main(["eval", "--method", "oracle", "--data", f"synthetic:{copy}:seen", "--frames",
                 "3", "--split", "val", "--out", str(out), "--no-plots"]) == 0
    assert load_results(out)["config"]["split"] == "val"


def test_frames_sweep_and_parsing(synth):
    root, _ = synth
    res = run_eval("oracle", f"co3d:{root}:synth_mug,synth_ball", num_frames=[3, 6],
                   protocols=("relpose",), dataset_options={"min_frames": 3})
    assert sorted({r["num_frames"] for r in res["results"]}) == [3, 6]
    assert all(sorted(r["per_category"]) == ["synth_ball", "synth_mug"] for r in res["results"])
    assert parse_frames("3:6") == [3, 4, 5, 6]
    assert parse_frames("10,5") == [5, 10]
    assert parse_frames(7) == [7]
    assert parse_sweep("solver=euler,heun") == ("solver", ["euler", "heun"])
    assert parse_method_spec("x=random") == ("x", "random", None)
    assert parse_method_spec("quacamfm:runs/abc") == ("quacamfm:abc", "quacamfm", "runs/abc")
    sweep = expand_sweep(["oracle"], "steps=1,2")
    assert [p.name for p in sweep] == ["oracle"]  # no steps to sweep


def test_a_new_method_is_one_catalog_entry(monkeypatch):
    class _Mine(OraclePredictor):
        pass

    spec = MethodSpec(name="unit_test_oracle", description="a test method",
                      build=lambda ctx: _Mine(ctx.device))
    monkeypatch.setitem(CATALOG, spec.name, spec)
    p = build_predictor("unit_test_oracle")
    assert isinstance(p, _Mine) and p.name == "unit_test_oracle"
    assert isinstance(build_predictor("consensus:unit_test_oracle").inner, _Mine)
    with pytest.raises(ValueError, match="takes no argument"):
        build_predictor("unit_test_oracle:x")


# ---------------------------------------------------------------- errors
def test_bad_inputs_give_clear_errors(synth, tmp_path, capsys):
    root, _ = synth
    spec = f"synthetic:{root}"
    with pytest.raises(ValueError, match="unknown method 'oracel'"):
        run_eval("oracel", spec, num_frames=3)
    missing = tmp_path / "no_such_run"
    with pytest.raises(FileNotFoundError, match="no_such_run"):
        run_eval(f"quacamfm:{missing}", spec, num_frames=3)
    with pytest.raises(ValueError, match="needs a checkpoint"):
        run_eval("quacamfm", spec, num_frames=3)
    with pytest.raises(ValueError, match="unknown dataset kind 'synthtic'"):
        parse_dataset_spec(f"synthtic:{root}")
    with pytest.raises(ValueError, match="KIND:PATH"):
        parse_dataset_spec(str(root))
    with pytest.raises(FileNotFoundError, match="dataset path not found: .*nowhere"):
        parse_dataset_spec(f"co3d:{tmp_path / 'nowhere'}")
    with pytest.raises(ValueError, match="seen, unseen or all|one of"):
        parse_dataset_spec(f"synthetic:{root}:unsen")
    with pytest.raises(FileNotFoundError, match="synth_meta.json"):
        run_eval("oracle", f"synthetic:{tmp_path}", num_frames=3)
    with pytest.raises(ValueError, match="frames"):
        parse_frames("3:x")
    with pytest.raises(ValueError, match=">= 2"):
        parse_frames("1")
    with pytest.raises(ValueError, match="KEY"):
        parse_sweep("stpes=1,2")
    with pytest.raises(ValueError, match="num_hypotheses"):
        run_eval("oracle", spec, num_frames=3, num_hypotheses=0)
    with pytest.raises(ValueError, match="unique"):
        run_eval(["oracle", "oracle"], spec, num_frames=3)
    # through the CLI: exit code 2 and the message on stderr
    assert main(["eval", "--method", "nope", "--data", spec, "--out", str(tmp_path / "o")]) == 2
    assert "unknown method 'nope'" in capsys.readouterr().err
    assert main(["eval", "report", str(tmp_path / "missing_dir")]) == 2
    assert "missing_dir" in capsys.readouterr().err
    with pytest.raises(ValueError, match="nothing to merge"):
        merge_results([])
