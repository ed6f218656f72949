#!/usr/bin/env python3
"""Results bookkeeping for scripts/results.sh (Python 3 standard library only).

  results_table.py record --run RUN_DIR --eval EVAL.json --dataset DS --agent A --seed S \
                          --out RECORD.json [--expert GAIT] [--variant TEXT] [--kendall KENDALL.json (sim-harness kendall)] [--command CMD ...]
      One record per (dataset, agent, seed): the evaluation report's success rates (sim-harness
      --json), the training budget read from the run folder (config.json, metrics.jsonl) and the
      commands that produced them.
  results_table.py ckpt-step CHECKPOINT
      Prints the step a lavl-train checkpoint was written at (its train_steps metadata).
  results_table.py curves --column LABEL=CURVE_DIR [--column ...] --out RESULTS.md --marker NAME
      Rewrites the table between `<!-- NAME -->` and `<!-- /NAME -->` in RESULTS.md: one row per
      training step that any CURVE_DIR has a `stepK.eval.json` for (scripts/results.sh
      --eval-every writes them), one column of success per LABEL.
  results_table.py selftest
      Checks the table on two synthetic records and the curves table.
  results_table.py table --results DIR --out RESULTS.md
      Rewrites the table between the markers in RESULTS.md (creating the file when missing) from
      every DIR/*.record.json: mean and spread over seeds, the budget next to every number, the
      paper's number for the same dataset name.
"""

import argparse
import glob
import json
import math
import os
import sys

BEGIN = "<!-- results-table:begin (scripts/results_table.py writes this part) -->"
END = "<!-- results-table:end -->"

# The LAVL paper's table "Full benchmark table" (docs/lavl.md 11): success %, mean and +- over
# 8 seeds, on OGBench's published (SAC-expert) datasets.
PAPER = {
    "pointmaze-medium-navigate": {"gcbc": (9, 6), "gcivl": (63, 6), "gciql": (53, 8), "qrl": (82, 5), "crl": (29, 7), "hiql": (79, 5), "lavl": (92, 1)},
    "pointmaze-large-navigate": {"gcbc": (29, 6), "gcivl": (45, 5), "gciql": (34, 3), "qrl": (86, 9), "crl": (39, 7), "hiql": (58, 5), "lavl": (93, 3)},
    "pointmaze-giant-navigate": {"gcbc": (1, 2), "gcivl": (0, 0), "gciql": (0, 0), "qrl": (68, 7), "crl": (27, 10), "hiql": (46, 9), "lavl": (91, 4)},
    "pointmaze-medium-stitch": {"gcbc": (23, 18), "gcivl": (70, 14), "gciql": (21, 9), "qrl": (80, 12), "crl": (0, 1), "hiql": (74, 6), "lavl": (90, 2)},
    "pointmaze-large-stitch": {"gcbc": (7, 5), "gcivl": (12, 6), "gciql": (31, 2), "qrl": (84, 15), "crl": (0, 0), "hiql": (13, 6), "lavl": (87, 8)},
    "pointmaze-giant-stitch": {"gcbc": (0, 0), "gcivl": (0, 0), "gciql": (0, 0), "qrl": (50, 8), "crl": (0, 0), "hiql": (0, 0), "lavl": (95, 2)},
    "antmaze-medium-navigate": {"gcbc": (29, 4), "gcivl": (72, 8), "gciql": (71, 4), "qrl": (88, 3), "crl": (95, 1), "hiql": (96, 1), "lavl": (97, 1)},
    "antmaze-large-navigate": {"gcbc": (24, 2), "gcivl": (16, 5), "gciql": (34, 4), "qrl": (75, 6), "crl": (83, 4), "hiql": (91, 2), "lavl": (93, 1)},
    "antmaze-giant-navigate": {"gcbc": (0, 0), "gcivl": (0, 0), "gciql": (0, 0), "qrl": (14, 3), "crl": (16, 3), "hiql": (65, 5), "lavl": (85, 2)},
    "antmaze-medium-stitch": {"gcbc": (45, 11), "gcivl": (44, 6), "gciql": (29, 6), "qrl": (59, 7), "crl": (53, 6), "hiql": (94, 1), "lavl": (97, 1)},
    "antmaze-large-stitch": {"gcbc": (3, 3), "gcivl": (18, 2), "gciql": (7, 2), "qrl": (18, 2), "crl": (11, 2), "hiql": (67, 5), "lavl": (92, 1)},
    "antmaze-giant-stitch": {"gcbc": (0, 0), "gcivl": (0, 0), "gciql": (0, 0), "qrl": (0, 0), "crl": (0, 0), "hiql": (2, 2), "lavl": (82, 2)},
    "humanoidmaze-medium-navigate": {"gcbc": (8, 2), "gcivl": (24, 2), "gciql": (27, 2), "qrl": (21, 8), "crl": (60, 4), "hiql": (89, 2), "lavl": (94, 1)},
    "humanoidmaze-large-navigate": {"gcbc": (1, 0), "gcivl": (2, 1), "gciql": (2, 1), "qrl": (5, 1), "crl": (24, 4), "hiql": (49, 4), "lavl": (74, 3)},
    "humanoidmaze-giant-navigate": {"gcbc": (0, 0), "gcivl": (0, 0), "gciql": (0, 0), "qrl": (1, 0), "crl": (3, 2), "hiql": (12, 4), "lavl": (83, 2)},
    "humanoidmaze-medium-stitch": {"gcbc": (29, 5), "gcivl": (12, 2), "gciql": (12, 3), "qrl": (18, 2), "crl": (36, 2), "hiql": (88, 2), "lavl": (93, 2)},
    "humanoidmaze-large-stitch": {"gcbc": (6, 3), "gcivl": (1, 1), "gciql": (0, 0), "qrl": (3, 1), "crl": (4, 1), "hiql": (28, 3), "lavl": (72, 3)},
    "humanoidmaze-giant-stitch": {"gcbc": (0, 0), "gcivl": (0, 0), "gciql": (0, 0), "qrl": (0, 0), "crl": (0, 0), "hiql": (3, 2), "lavl": (80, 1)},
}
# The paper's budget: 1M gradient steps, batch 1024, 512-wide networks.
PAPER_STEPS, PAPER_BATCH, PAPER_WIDTH = 1_000_000, 1024, 512
AGENT_ORDER = {"lavl": 0, "lavl-hv": 1, "hiql": 2, "gcivl": 3, "gciql": 4, "qrl": 5, "crl": 6, "gcbc": 7}

HEADER = """# Results

Success rates of our LAVL, HIQL and GCIVL runs, evaluated as OGBench does (five tasks x 50
episodes, mean action, clipped) through the exported blob and `sim-harness`, next to the
paper's numbers for the same dataset names. Theirs come from OGBench's published datasets
(SAC experts); ours from the datasets `sim-harness generate` makes with our scripted experts, so
the columns compare methods, not identical data. Every number here is regenerated by
`scripts/results.sh` (see its header for the exact commands).

"""


def fail(msg):
    sys.exit(f"results_table.py: error: {msg}")


def write_atomic(path, text):
    """The project's atomic write (lavl-datafiles' `write_atomic`, here for the scripts): a
    temporary file in the same folder, synced, renamed over `path`, then the folder synced; on
    error the temporary file is removed and the previous file stays."""
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    tmp = os.path.join(folder, f".{os.path.basename(path)}.tmp-{os.getpid()}")
    try:
        with open(tmp, "w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_json(path, obj):
    write_atomic(path, json.dumps(obj, indent=2, sort_keys=True) + "\n")


def cmd_record(a):
    with open(a.eval) as f:
        ev = json.load(f)
    cfg_path = os.path.join(a.run, "config.json")
    cfg = {}
    if os.path.exists(cfg_path):
        with open(cfg_path) as f:
            cfg = json.load(f)
    # The step actually reached (the config's `steps` is the target).
    trained = None
    metrics = os.path.join(a.run, "metrics.jsonl")
    if os.path.exists(metrics):
        with open(metrics) as f:
            for line in f:
                line = line.strip()
                if line:
                    try:
                        trained = json.loads(line).get("step", trained)
                    except json.JSONDecodeError:
                        pass
    # The checkpoint's own step count wins: metrics lines are only written every log interval.
    ck = os.path.join(a.run, "checkpoint.safetensors")
    if os.path.exists(ck):
        steps = checkpoint_step(ck)
        if steps is not None:
            trained = steps
    rec = {
        "dataset": a.dataset,
        "agent": a.agent,
        **({"expert": a.expert} if a.expert else {}),
        **({"variant": a.variant} if a.variant else {}),
        "seed": a.seed,
        "success_rate": ev["success_rate"],
        "task_success": [t["success_rate"] for t in ev["tasks"]],
        "episodes_per_task": ev["episodes_per_task"],
        "eval_seed": ev["seed"],
        "eval_env": ev["env"],
        "budget": {
            "steps_target": cfg.get("steps"),
            "steps_trained": trained,
            "batch_size": cfg.get("batch_size"),
            "value_hidden": cfg.get("value_hidden"),
            "actor_hidden": cfg.get("actor_hidden"),
            "discount": cfg.get("discount"),
        },
        "dataset_file": a.dataset_file,
        "commands": a.command or [],
    }
    if a.kendall and os.path.exists(a.kendall):
        with open(a.kendall) as f:
            rec["kendall"] = json.load(f)
    write_json(a.out, rec)


def checkpoint_step(path):
    """The `train_steps` metadata of a lavl-train safetensors checkpoint (None when absent)."""
    with open(path, "rb") as f:
        n = int.from_bytes(f.read(8), "little")
        header = json.loads(f.read(n))
    steps = header.get("__metadata__", {}).get("train_steps")
    return None if steps is None else int(steps)


def cmd_ckpt_step(a):
    steps = checkpoint_step(a.checkpoint)
    if steps is None:
        fail(f"{a.checkpoint}: no train_steps in the safetensors metadata")
    print(steps)


def fmt_budget(b):
    steps = b.get("steps_trained") or b.get("steps_target")
    vh, ah = b.get("value_hidden") or [], b.get("actor_hidden") or []
    widths = "x".join(map(str, vh)) if vh == ah else f"V {'x'.join(map(str, vh))}, pi {'x'.join(map(str, ah))}"
    s = f"{steps:,} x {b.get('batch_size')}, {widths}" if steps is not None else "?"
    below = (steps is not None and steps < PAPER_STEPS) or (b.get("batch_size") or 0) < PAPER_BATCH \
        or any(w < PAPER_WIDTH for w in vh + ah)
    return s + (" (below paper)" if below else "")


def spread(xs):
    mean = sum(xs) / len(xs)
    if len(xs) == 1:
        return mean, None
    return mean, math.sqrt(sum((x - mean) ** 2 for x in xs) / (len(xs) - 1))


def cmd_table(a):
    recs = []
    for p in sorted(glob.glob(os.path.join(a.results, "*.record.json"))):
        with open(p) as f:
            recs.append(json.load(f))
    groups = {}
    for r in recs:
        # Datasets of one name made by different experts (the ant's gaits) are separate rows.
        ds = r["dataset"] + (f" ({r['expert']} expert" if r.get("expert") else "")
        if r.get("variant"):
            ds += ("; " if r.get("expert") else " (") + r["variant"]
        if r.get("expert") or r.get("variant"):
            ds += ")"
        groups.setdefault((ds, r["dataset"], r["agent"]), []).append(r)
    lines = [
        "| dataset | agent | ours: success % (mean +- std over seeds) | seeds | per seed | budget (steps x batch, widths) | eval | Kendall order consistency (V on expert trajectories) | paper |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for (ds, name, agent), rs in sorted(groups.items(), key=lambda kv: (kv[0][0], AGENT_ORDER.get(kv[0][2], 9))):
        rs.sort(key=lambda r: r["seed"])
        mean, sd = spread([100.0 * r["success_rate"] for r in rs])
        ours = f"{mean:.1f}" + (f" +- {sd:.1f}" if sd is not None else "")
        per_seed = ", ".join(f"{100.0 * r['success_rate']:.0f}" for r in rs)
        budgets = sorted({fmt_budget(r["budget"]) for r in rs})
        evals = sorted({f"5 x {r['episodes_per_task']}" for r in rs})
        ks = [r["kendall"]["kendall_mean"] for r in rs if "kendall" in r]
        kend = f"{sum(ks) / len(ks):.3f}" if ks else "-"
        paper = PAPER.get(name, {}).get(agent)
        paper_s = f"{paper[0]} +- {paper[1]}" if paper else "-"
        lines.append(f"| {ds} | {agent.upper()} | {ours} | {len(rs)} | {per_seed} | {'; '.join(budgets)} | {', '.join(evals)} | {kend} | {paper_s} |")
    if not groups:
        lines.append("| (no runs yet) | | | | | | | | |")
    block = "\n".join([BEGIN, "", *lines, "", END])
    text = HEADER + block + "\n"
    if os.path.exists(a.out):
        with open(a.out) as f:
            old = f.read()
        if BEGIN in old and END in old:
            text = old[:old.index(BEGIN)] + block + old[old.index(END) + len(END):]
        else:
            text = old.rstrip("\n") + "\n\n" + block + "\n"
    write_atomic(a.out, text)
    print(f"{a.out}: {len(groups)} rows from {len(recs)} records")


def curve_points(directory):
    """{step: success rate} of every stepK.eval.json in a curve folder."""
    points = {}
    for path in glob.glob(os.path.join(directory, "step*.eval.json")):
        name = os.path.basename(path)
        step = name[len("step"):-len(".eval.json")]
        if step.isdigit():
            with open(path) as f:
                points[int(step)] = json.load(f)["success_rate"]
    return points


def curves_table(columns):
    """Markdown table: steps down, one success column per (label, {step: rate})."""
    steps = sorted({s for _, pts in columns for s in pts})
    lines = ["| steps | " + " | ".join(label for label, _ in columns) + " |",
             "| --- |" + " --- |" * len(columns)]
    for s in steps:
        cells = [f"{100 * pts[s]:.0f}%" if s in pts else "" for _, pts in columns]
        lines.append(f"| {s:,} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def replace_between(text, marker, body):
    """`text` with the part between `<!-- marker -->` and `<!-- /marker -->` replaced."""
    start, end = f"<!-- {marker} -->", f"<!-- /{marker} -->"
    i, j = text.find(start), text.find(end)
    if i < 0 or j < i:
        fail(f"markers {start} ... {end}: expected both, in that order, in the file")
    return text[: i + len(start)] + "\n" + body + text[j:]


def cmd_curves(a):
    columns = []
    for c in a.column:
        label, sep, directory = c.partition("=")
        if not sep:
            fail(f"--column {c!r}: expected LABEL=CURVE_DIR")
        pts = curve_points(directory)
        if not pts:
            fail(f"--column {label}: no stepK.eval.json in {directory}")
        columns.append((label, pts))
    with open(a.out) as f:
        text = f.read()
    with open(a.out, "w") as f:
        f.write(replace_between(text, a.marker, curves_table(columns)))


def cmd_selftest(_a):
    import tempfile
    with tempfile.TemporaryDirectory() as d:
        budget = {"steps_target": 1000, "steps_trained": 1000, "batch_size": 256,
                  "value_hidden": [512, 512, 512], "actor_hidden": [512, 512, 512]}
        for seed, sr in [(0, 0.9), (1, 0.7)]:
            write_json(os.path.join(d, f"r{seed}.record.json"),
                       {"dataset": "antmaze-medium-navigate", "agent": "lavl", "seed": seed,
                        "success_rate": sr, "episodes_per_task": 50, "budget": budget})
        md = os.path.join(d, "results.md")
        with open(md, "w") as f:
            f.write("# Results\n\nprose kept\n\n" + BEGIN + "\nold\n" + END + "\n\nmore prose\n")
        cmd_table(argparse.Namespace(results=d, out=md))
        text = open(md).read()
        # mean 80, sample std sqrt(((10)^2 + (10)^2) / 1) = 14.1
        row = "| antmaze-medium-navigate | LAVL | 80.0 +- 14.1 | 2 | 90, 70 | 1,000 x 256, 512x512x512 (below paper) | 5 x 50 | - | 97 +- 1 |"
        assert row in text, text
        assert "prose kept" in text and "more prose" in text and "old" not in text, text
    table = curves_table([("A", {10000: 0.18, 20000: 0.5}), ("B", {20000: 1.0})])
    assert table.splitlines()[2] == "| 10,000 | 18% |  |", table
    assert table.splitlines()[3] == "| 20,000 | 50% | 100% |", table
    doc = replace_between("a\n<!-- m -->\nold\n<!-- /m -->\nb", "m", "new\n")
    assert doc == "a\n<!-- m -->\nnew\n<!-- /m -->\nb", doc
    print("results_table.py selftest: ok")


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("record")
    r.add_argument("--run", required=True)
    r.add_argument("--eval", required=True)
    r.add_argument("--dataset", required=True)
    r.add_argument("--dataset-file")
    r.add_argument("--agent", required=True)
    r.add_argument("--seed", type=int, required=True)
    r.add_argument("--expert", help="the scripted expert that made the dataset, e.g. reflex or trot")
    r.add_argument("--variant", help="what else sets the row apart (data or config), shown after the expert")
    r.add_argument("--kendall")
    r.add_argument("--command", action="append")
    r.add_argument("--out", required=True)
    sub.add_parser("selftest")
    c = sub.add_parser("ckpt-step")
    c.add_argument("checkpoint")
    cv = sub.add_parser("curves")
    cv.add_argument("--column", action="append", required=True)
    cv.add_argument("--out", required=True)
    cv.add_argument("--marker", required=True)
    t = sub.add_parser("table")
    t.add_argument("--results", required=True)
    t.add_argument("--out", required=True)
    a = p.parse_args()
    {"record": cmd_record, "table": cmd_table, "curves": cmd_curves,
     "selftest": cmd_selftest, "ckpt-step": cmd_ckpt_step}[a.cmd](a)


if __name__ == "__main__":
    main()
