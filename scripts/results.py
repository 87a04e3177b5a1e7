#!/usr/bin/env python3
"""Writes docs/RESULTS.md, and the results summary block of README.md, from run directories'
own files, so that no figure there can drift from the runs it came from. Never edit either by
hand: change the manifest (docs/results.toml) or rerun the runs, then run this again.

Usage: scripts/results.py [--collect] [--archive DIR] [--manifest FILE] [--out FILE] [--readme FILE|--no-readme]

The pages are generated from an archive of the few small files read of each run (report.json,
each iteration's verdicts.jsonl, which held-out stream it used; calibration and tables JSON),
docs/archive/ by default, committed beside the pages, since run directories are large and not in
the repository. `--collect` first copies those files from the runs named in the manifest into
the archive (a run no longer on disk keeps its archived copy); without it nothing is read
outside the archive, so the pages can be regenerated on any clone.

The manifest names, for each group of results, the command that made the runs and the run
directories (relative to the repository root, or absolute):

    machine = "..."                        # where the runs ran
    note = "..."                           # optional: a paragraph under it
    [[default]]                            # a task's built-in default over run seeds
    task = "cylinder-to-box"
    command = "s2s run --seed S --out runs/default-sS"
    runs = ["runs/default-s0", ...]
    grid-episodes = 40                     # the grid's size where the config leaves it unset
    paper = {task = "Can Stacking", seeds-only = 7.50, seed2scale = 65.90}   # optional
    [[verifier]]                           # the loop with another verifier beside the oracle's
    name = "learned, 16 labels"
    command = "..."
    labels = "..."                         # what stands in for a person's marks, if anything
    pairs = [["runs/default-s0", "runs/learned16-s0"], ...]
    [[paper]]                              # `s2s experiment paper` outputs, one per run seed
    command = "s2s experiment paper --run runs/default-sS --out runs/paper-sS"
    files = ["runs/paper-s0/tables.json", ...]
    grid-episodes = 40                     # the grid the tables' policy figures are rates on
    [[calibration]]                        # `s2s verify calibrate --json` outputs
    name = "learned, 0 labels"
    command = "..."
    files = ["runs/calibration/x.json", ...]

Held-out figures are the reporting set's: only ever reported. A run whose held-out files are
of the stream the set had before it was re-keyed is marked as such.
"""
import json
import math
import os
import shutil
import sys
import tomllib

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# Where the files read of the runs are kept, and whether to refresh them from the runs first.
ARCHIVE = os.path.join(ROOT, "docs", "archive")
COLLECT = False
Z = 1.959964


def fail(message):
    print(f"error: {message}", file=sys.stderr)
    sys.exit(2)


def wilson(k, n):
    if n == 0:
        return (0.0, 1.0)
    p = k / n
    d = 1 + Z * Z / n
    centre = (p + Z * Z / (2 * n)) / d
    half = Z * math.sqrt(p * (1 - p) / n + Z * Z / (4 * n * n)) / d
    return (max(0.0, centre - half), min(1.0, centre + half))


def rate(k, n):
    """`k/n = p % [lo, hi]` (Wilson 95 %)."""
    if n == 0:
        return "-"
    lo, hi = wilson(k, n)
    return f"{k}/{n} = {100 * k / n:.1f} % [{100 * lo:.1f}, {100 * hi:.1f}]"


def spread(values):
    """The range of per-run-seed rates, in %."""
    values = [v for v in values if v is not None]
    if not values:
        return "-"
    return f"{100 * min(values):.1f}-{100 * max(values):.1f} %"


def path_of(name):
    return name if os.path.isabs(name) else os.path.join(ROOT, name)


def archived(name, part, required=True):
    """The archive's copy of `part` of the manifest's path `name` (a run directory, or a file
    with part ""); with --collect it is copied there from the run first. None when the file is
    neither in the run nor in the archive and not `required`."""
    if "\0" in name or ".." in name.replace("\\", "/").split("/"):
        fail(f"{name!r} in the manifest goes up a directory ('..'), which the archive cannot hold")
    copy = os.path.join(ARCHIVE, name.lstrip("/"), part) if part else os.path.join(ARCHIVE, name.lstrip("/"))
    live = os.path.join(path_of(name), part) if part else path_of(name)
    if COLLECT and os.path.isfile(live):
        os.makedirs(os.path.dirname(copy), exist_ok=True)
        shutil.copyfile(live, copy)
    if os.path.isfile(copy):
        return copy
    if required:
        fail(f"{os.path.join(name, part) if part else name} does not exist in the archive {ARCHIVE}"
             + ("" if COLLECT else " (scripts/results.py --collect copies it from the run)"))
    return None


def read_json(path):
    try:
        with open(path) as f:
            return json.load(f)
    except FileNotFoundError:
        fail(f"{path} does not exist")
    except (OSError, ValueError) as e:
        fail(f"{path} cannot be read: {e}")


class Run:
    """What the results read of one run directory."""

    def __init__(self, name, grid_episodes):
        self.name = name
        self.report = read_json(archived(name, "report.json"))
        self.config = self.report.get("config", {})
        self.seed = self.config.get("seed")
        self.grid_n = self.config.get("eval-episodes") or grid_episodes
        self.held_out = {(r["model"], r["task"]): (r["successes"], r["episodes"]) for r in self.report.get("held_out", [])}
        # A run's first iteration keeps the held-out file of the stream its figures are of.
        sealed = archived(name, "iterations/iter-000/held-out-sealed.json", required=False)
        old = archived(name, "iterations/iter-000/held-out.json", required=False)
        self.sealed = sealed is not None or old is None
        self.verdict_files = {
            row["iteration"]: archived(name, f"iterations/iter-{row['iteration']:03}/verdicts.jsonl", required=False)
            for row in self.report.get("iterations", [])
        }

    def rows(self, task):
        return [r for r in self.report.get("iterations", []) if r["task"] == task]

    def grid(self, task, iteration):
        """The collector's grid successes and episodes at `iteration` (-1: the last)."""
        rows = self.rows(task)
        if not rows:
            return None
        row = rows[iteration]
        return (round(row["success_rate"] * self.grid_n), self.grid_n)

    def held(self, model, task):
        return self.held_out.get((model, task))

    def verdicts(self, task):
        """Per iteration: (admitted, admitted that succeeded, successes) from the recorded outcome."""
        out = []
        for row in self.rows(task):
            path = self.verdict_files.get(row["iteration"])
            if path is None:
                continue
            admitted = good = successes = 0
            with open(path) as f:
                for line in f:
                    v = json.loads(line)
                    if v.get("task", task) != task:
                        continue
                    successes += bool(v["predicate_success"])
                    admitted += bool(v["admitted"])
                    good += bool(v["admitted"] and v["predicate_success"])
            out.append((row["iteration"], admitted, good, successes))
        return out


def pooled(pairs):
    pairs = [p for p in pairs if p is not None]
    return (sum(k for k, _ in pairs), sum(n for _, n in pairs))


def share(pairs):
    return None if pairs is None or pairs[1] == 0 else pairs[0] / pairs[1]


def gain(after, before):
    """The pooled difference of two rates, in points."""
    (a, n), (b, m) = after, before
    if n == 0 or m == 0:
        return None
    return 100 * (a / n - b / m)


def default_section(group):
    task = group["task"]
    runs = [Run(name, group.get("grid-episodes", 40)) for name in group["runs"]]
    lines = [f"### {task}: the built-in default over run seeds {', '.join(str(r.seed) for r in runs)}", ""]
    lines += [f"`{group['command']}`", ""]
    if not all(r.sealed for r in runs):
        lines += ["Held-out figures marked * are of the stream the held-out set had before it was re-keyed, which earlier decisions read.", ""]
    header = "| run | run seed | collector, grid: iteration 0 | final | collector, held-out: iteration 0 | final | target, held-out: seeds only | curated |"
    lines += [header, "|" + "---|" * 8]
    models = [("collector iteration 0", "c0"), ("collector", "cf"), ("target seeds-only", "t0"), ("target curated", "tc")]
    cells = {key: [] for _, key in models}
    grids = {"g0": [], "gf": []}
    for r in runs:
        mark = "" if r.sealed else "*"
        g0, gf = r.grid(task, 0), r.grid(task, -1)
        grids["g0"].append(g0)
        grids["gf"].append(gf)
        row = [f"`{r.name}`", str(r.seed), rate(*g0) if g0 else "-", rate(*gf) if gf else "-"]
        for model, key in models:
            value = r.held(model, task)
            cells[key].append(value)
            row.append(rate(*value) + mark if value else "-")
        lines.append("| " + " | ".join(row) + " |")
    pool = {key: pooled(values) for key, values in {**cells, **grids}.items()}
    stale = "" if all(r.sealed for r in runs) else "*"
    lines.append(
        "| **pooled** | | "
        + " | ".join(rate(*pool[k]) + ("" if k.startswith("g") else stale) for k in ["g0", "gf", "c0", "cf", "t0", "tc"])
        + " |"
    )
    lines.append(
        "| spread over run seeds | | "
        + " | ".join(spread([share(v) for v in (grids if k.startswith("g") else cells)[k]]) for k in ["g0", "gf", "c0", "cf", "t0", "tc"])
        + " |"
    )
    lines.append("")
    collector_gain, target_gain = gain(pool["cf"], pool["c0"]), gain(pool["tc"], pool["t0"])
    if collector_gain is not None:
        lines.append(f"- The loop's gain on the held-out starts, pooled: collector {collector_gain:+.1f} points (final minus iteration 0), target {target_gain:+.1f} points (curated minus seeds only)."
                     if target_gain is not None else f"- The loop's gain on the held-out starts, pooled: collector {collector_gain:+.1f} points (final minus iteration 0).")
    admitted = [sum(a for _, a, _, _ in r.verdicts(task)) for r in runs]
    lines.append(f"- Rollouts admitted over the loop, per run seed: {', '.join(map(str, admitted))} (verifier `{runs[0].config.get('verifier')}`, gamma {runs[0].config.get('gamma')}).")
    lines.append("")
    summary = []
    if pool["c0"][1] and pool["cf"][1]:
        summary.append(f"| {task}, `{runs[0].config.get('verifier')}` verifier: the collector, iteration 0 / final | {rate(*pool['c0'])} | {rate(*pool['cf'])} | | | {len(runs)} |")
    if pool["t0"][1] and pool["tc"][1]:
        paper = group.get("paper", {})
        theirs = f"{paper['seeds-only']:.2f} % | {paper['seed2scale']:.2f} % ({paper['task']})" if paper else " | "
        summary.append(f"| {task}, `{runs[0].config.get('verifier')}` verifier: the target, seeds only / curated | {rate(*pool['t0'])} | {rate(*pool['tc'])} | {theirs} | {len(runs)} |")
    return lines, summary


def heading(title, group):
    """A group's heading, its command, and what stands in for a person's labels if anything."""
    lines = [f"### {title}", "", f"`{group['command']}`", ""]
    if group.get("labels"):
        lines += [f"Labels: {group['labels']}", ""]
    return lines


def verifier_section(group):
    lines = heading(f"The loop with the `{group['name']}` verifier beside the oracle's", group) + [
        "| runs (oracle / this verifier) | admitted | admitted that succeeded (precision) | successes admitted (recall) | collector, held-out final: oracle / this | target curated, held-out: oracle / this |",
        "|---|---|---|---|---|---|",
    ]
    totals = {"admitted": 0, "good": 0, "successes": 0}
    held = {"o0": [], "of": [], "l0": [], "lf": [], "ot0": [], "otc": [], "lt0": [], "ltc": []}
    for oracle_name, other_name in group["pairs"]:
        oracle, other = Run(oracle_name, 40), Run(other_name, 40)
        task = other.config.get("tasks", ["?"])[0]
        counts = other.verdicts(task)
        admitted, good, successes = (sum(c[i] for c in counts) for i in (1, 2, 3))
        for key, value in (("admitted", admitted), ("good", good), ("successes", successes)):
            totals[key] += value
        for prefix, run in (("o", oracle), ("l", other)):
            held[prefix + "0"].append(run.held("collector iteration 0", task))
            held[prefix + "f"].append(run.held("collector", task))
            held[prefix + "t0"].append(run.held("target seeds-only", task))
            held[prefix + "tc"].append(run.held("target curated", task))
        def show(value, run):
            return (rate(*value) + ("" if run.sealed else "*")) if value else "not reached"

        lines.append(
            f"| `{oracle_name}` / `{other_name}` (iterations {', '.join(str(c[0]) for c in counts)}) | {admitted} | {rate(good, admitted)} | {rate(good, successes)} | "
            f"{show(held['of'][-1], oracle)} / {show(held['lf'][-1], other)} | {show(held['otc'][-1], oracle)} / {show(held['ltc'][-1], other)} |"
        )
    lines.append(
        f"| **all** | {totals['admitted']} | {rate(totals['good'], totals['admitted'])} | {rate(totals['good'], totals['successes'])} | | |"
    )
    lines.append("")
    if any(not Run(name, 40).sealed for pair in group["pairs"] for name in pair):
        lines += ["Held-out figures marked * are of the stream the held-out set had before it was re-keyed.", ""]
    complete = all(v is not None for values in held.values() for v in values)
    if complete:
        p = {k: pooled(v) for k, v in held.items()}
        def kept(after, before, oracle_after, oracle_before):
            ours, theirs = gain(p[after], p[before]), gain(p[oracle_after], p[oracle_before])
            if theirs is None or theirs <= 0:
                return f"- (the oracle's gain is {theirs:+.1f} points, nothing to keep; this verifier's {ours:+.1f})"
            return f"{100 * ours / theirs:.0f} % ({ours:+.1f} of the oracle's {theirs:+.1f} points)"

        lines.append(
            "- Share of the oracle's held-out gain kept, pooled over the pairs: collector (final minus iteration 0) "
            + kept("lf", "l0", "of", "o0")
            + "; target (curated minus seeds only) "
            + kept("ltc", "lt0", "otc", "ot0")
            + "."
        )
    else:
        lines.append("- Share of the oracle's held-out gain kept: not computed, since some held-out figures were not reached (the runs are unfinished).")
    lines.append("")
    summary = []
    lf, ltc = pooled(held["lf"]), pooled(held["ltc"])
    if lf[1]:
        summary.append(
            f"| {task}, `{group['name']}` verifier: the collector, iteration 0 / final (what it admitted that succeeded: {rate(totals['good'], totals['admitted'])}) "
            f"| {rate(*pooled(held['l0']))} | {rate(*lf)} | | | {len(group['pairs'])} |"
        )
    if ltc[1]:
        summary.append(f"| {task}, `{group['name']}` verifier: the target, seeds only / curated | {rate(*pooled(held['lt0']))} | {rate(*ltc)} | | | {len(group['pairs'])} |")
    return lines, summary


def calibration_section(group):
    lines = heading(f"Calibration: `{group['name']}` against the oracle", group)
    lines += ["| rollouts | TP | FP | FN | TN | precision | recall | AUROC |", "|---|---|---|---|---|---|---|---|"]
    total = [0, 0, 0, 0]
    for name in group["files"]:
        c = read_json(archived(name, ""))["calibration"]
        tp, fp, fn, tn = c["true_positives"], c["false_positives"], c["false_negatives"], c["true_negatives"]
        total = [a + b for a, b in zip(total, (tp, fp, fn, tn))]
        auroc = "-" if c.get("auroc") is None else f"{c['auroc']:.3f}"
        lines.append(f"| `{name}` | {tp} | {fp} | {fn} | {tn} | {rate(tp, tp + fp)} | {rate(tp, tp + fn)} | {auroc} |")
    tp, fp, fn, tn = total
    lines += [f"| **pooled** | {tp} | {fp} | {fn} | {tn} | {rate(tp, tp + fp)} | {rate(tp, tp + fn)} | - |", ""]
    return lines


def paper_section(group):
    """The paper's Tables II and III from `s2s experiment paper`'s tables.json, pooled over run seeds."""
    n = group.get("grid-episodes", 40)
    tables = [read_json(archived(name, "")) for name in group["files"]]
    lines = [f"### The paper's Tables II and III over {len(tables)} run seed(s)", "", f"`{group['command']}`", ""]
    lines += [
        "Table II, like with like: the target model trained on the 4 seeds plus MimicGen's episodes, or on the run's curated data of the same size; "
        "its success on the grid (the development set, pooled counts), and the generated episodes replayed open loop (unperturbed, and with the object moved).",
        "",
        "| task | data | episodes | policy, grid | replay | replay, perturbed |",
        "|---|---|---|---|---|---|",
    ]
    rows = {}
    for table in tables:
        for row in table.get("table2", []):
            for data in ("mimicgen", "seed2scale"):
                column = row[data]
                entry = rows.setdefault((row["task"], data), {"episodes": [], "policy": [0, 0], "replay": [0, 0], "perturbed": [0, 0]})
                entry["episodes"].append(column["episodes"])
                entry["policy"] = [entry["policy"][0] + round(column["policy_success"] * n), entry["policy"][1] + n]
                replayed = column["replayed"]
                entry["replay"] = [entry["replay"][0] + round(column["replay_success"] * replayed), entry["replay"][1] + replayed]
                entry["perturbed"] = [entry["perturbed"][0] + round(column["replay_success_perturbed"] * replayed), entry["perturbed"][1] + replayed]
    for (task, data), e in sorted(rows.items()):
        lines.append(
            f"| {task} | {data} | {', '.join(map(str, e['episodes']))} | {rate(*e['policy'])} | {rate(*e['replay'])} | {rate(*e['perturbed'])} |"
        )
    lines += ["", "Table III, means over each dataset's episodes, then the range over run seeds:", "",
              "| task | data | total variation | mean absolute jerk | HF power ratio |", "|---|---|---|---|---|"]
    metrics = {}
    for table in tables:
        for row in table.get("table3", []):
            metrics.setdefault((row["task"], row["data"]), []).append(row["metrics"])
    for (task, data), values in sorted(metrics.items()):
        cell = lambda key: f"{min(v[key] for v in values):.4g}-{max(v[key] for v in values):.4g}" if len(values) > 1 else f"{values[0][key]:.4g}"
        lines.append(f"| {task} | {data} | {cell('total_variation')} | {cell('mean_abs_jerk')} | {cell('hf_power_ratio')} |")
    lines.append("")
    return lines


def main(argv):
    global ARCHIVE, COLLECT
    manifest, out, readme = os.path.join(ROOT, "docs", "results.toml"), os.path.join(ROOT, "docs", "RESULTS.md"), os.path.join(ROOT, "README.md")
    args = list(argv)
    while args:
        flag = args.pop(0)
        if flag == "--no-readme":
            readme = None
        elif flag == "--collect":
            COLLECT = True
        elif flag in ("--manifest", "--out", "--readme", "--archive") and args:
            value = args.pop(0)
            if flag == "--archive":
                ARCHIVE = os.path.abspath(value)
            elif flag == "--manifest":
                manifest = value
            elif flag == "--out":
                out = value
            else:
                readme = value
        else:
            fail(f"unknown argument {flag!r} (usage: scripts/results.py [--collect] [--archive DIR] [--manifest FILE] [--out FILE] [--readme FILE|--no-readme])")
    try:
        with open(manifest, "rb") as f:
            spec = tomllib.load(f)
    except (OSError, tomllib.TOMLDecodeError) as e:
        fail(f"{manifest}: {e}")
    doc = [
        "# Results",
        "",
        "Generated by `scripts/results.py` from the runs named in `docs/results.toml` (their files read here are archived in `docs/archive/`); do not edit by hand.",
        "Every rate is successes/episodes with its Wilson 95 % interval; pooled rows add the run seeds' counts.",
        "Held-out figures are the reporting set's (a seeded stream of starts of its own), only ever reported;",
        "settings are decided on the evaluation grid (the development set) or on `s2s eval --validation`.",
        "",
        f"Machine: {spec.get('machine', 'not stated')}.",
        "",
    ]
    if spec.get("note"):
        doc += [str(spec["note"]), ""]
    summaries = []
    sections = [
        ("default", "The built-in default", default_section),
        ("verifier", "Verifiers that do not read the simulator", verifier_section),
        ("paper", "The paper's tables", lambda group: (paper_section(group), [])),
        ("calibration", "Verifier calibration", lambda group: (calibration_section(group), [])),
    ]
    for key, heading, section in sections:
        if spec.get(key):
            doc += [f"## {heading}", ""]
            for group in spec[key]:
                lines, summary = section(group)
                doc += lines
                summaries += summary
    departures = os.path.join(ROOT, "docs", "departures.md")
    if spec.get("departures", True) and os.path.isfile(departures):
        body = open(departures).read().strip().split("\n", 1)
        doc += ["## Departures from the paper", "", body[1].strip() if len(body) > 1 else "", ""]
    with open(out, "w") as f:
        f.write("\n".join(doc).rstrip() + "\n")
    if readme:
        block = ["<!-- results-summary: generated by scripts/results.py -->"]
        if summaries:
            block += [
                "| held-out success (pooled over run seeds) | before the loop | after it | paper: before | paper: after | run seeds |",
                "|---|---|---|---|---|---|",
                *summaries,
            ]
        block += ["", "Every figure with its interval, command and run seeds: [docs/RESULTS.md](docs/RESULTS.md).", "<!-- /results-summary -->"]
        text = open(readme).read()
        start, end = text.find("<!-- results-summary:"), text.find("<!-- /results-summary -->")
        if start < 0 or end < start:
            fail(f"{readme} has no results-summary block")
        text = text[:start] + "\n".join(block) + text[end + len("<!-- /results-summary -->"):]
        with open(readme, "w") as f:
            f.write(text)


if __name__ == "__main__":
    try:
        main(sys.argv[1:])
    except (KeyError, TypeError, ValueError, AttributeError, IndexError) as e:
        # A manifest missing a key, or a run's file of another shape: one line, nothing written.
        fail(f"the manifest or a run's files do not hold what scripts/results.py reads ({type(e).__name__}: {e})")
