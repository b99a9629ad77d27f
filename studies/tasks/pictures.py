"""Pictures for the README and the docs site: real episodes, drawn with the
environments' own frames (``env.render()``, tissue_env/envs/rendering.py).

* ``invasion.gif``: the default task (``tissue_env/Therapy-v0``), one
  patient (``--seed``) twice: untreated, where the mutant droplet invades,
  and under a constant full dose of raise_a0 (``agents.ConstantDose``, the
  dose of scripts/demo.py), where it is driven out; the mutant fraction
  f(t) of both below.
* ``task_<name>.png`` for each therapy task (resistance, toxicity,
  collateral, hidden): the tissue at four times of one episode under the
  task's reference policy (``agents.reference_policy``), the tumour
  fraction against no therapy on the same patient, and the doses with
  the quantity the task limits (toxicity, tissue size, resident loss).

    python -m studies.tasks.pictures [--out docs/img] [--seed 100000] [--tasks resistance,toxicity,...]

About 20 s on one core after the kernels are compiled (every episode is a
single env at the reference fidelity, rendered every control step).  The
command that made a PNG is in its metadata ("Description").
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from studies import report
from tissue_env import cli
from tissue_env.envs.catalog import THERAPY_TASKS

SCRIPT = "-m studies.tasks.pictures"
DEFAULT_TASK = "tissue_env/Therapy-v0"
TASKS = THERAPY_TASKS
TYPE_NAMES = ("resident", "mutant", "resistant mutant")
ENDINGS = {"fixed": "the mutant took over", "extinct": "the mutant is gone"}   # the env's end reasons, in words


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def episode(task, agent_factory, seed, overrides=None):
    """One rendered episode of ``task`` (a registered id) on patient ``seed``.

    ``agent_factory(config) -> agent`` (the ``agents`` call, state passed
    back each step).  Returns a dict of per-control-step lists (index 0 is
    the state after reset): ``step``, ``f`` (tumour fraction), ``f_m`` and
    ``f_x`` (sensitive and resistant, when the task has a resistant type),
    ``n``, ``toxicity`` and ``resident_loss`` (where the task reports them),
    ``doses`` (the doses in force during the step that ends there: row 0
    is zeros), ``frames`` (the rendered tissue, dose bars cropped off), and
    ``reason``, ``return``, ``names`` (therapy names), ``config``, ``variant``.
    """
    import gymnasium as gym

    import tissue_env  # noqa: F401  (registers the ids)

    env = gym.make(task, render_mode="rgb_array", **(overrides or {}))
    cfg = env.unwrapped.config
    agent = agent_factory(cfg)
    obs, info = env.reset(seed=seed)
    rec = {k: [] for k in ("step", "f", "f_m", "f_x", "n", "toxicity", "resident_loss", "doses", "frames")}

    def keep(info, doses):
        frame = env.render()
        rec["frames"].append(frame[-frame.shape[1]:])   # the tissue: the rows above it are the env's dose bars
        rec["step"].append(info["control_step"])
        rec["doses"].append(np.asarray(doses, float))
        for k in ("f", "f_m", "f_x", "n", "toxicity", "resident_loss"):
            rec[k].append(info.get(k, np.nan))

    keep(info, np.zeros(len(cfg.therapies)))
    state, start, ret = None, True, 0.0
    while True:
        action, state = agent.predict(obs, state=state, episode_start=np.array([start]))
        start = False
        obs, r, term, trunc, info = env.step(action)
        ret += float(r)
        keep(info, info["doses"])
        if term or trunc:
            break
    env.close()
    rec.update(reason=info["reason"], names=[t.name for t in cfg.therapies], config=cfg, variant=info.get("variant"),
               **{"return": ret})
    return rec


def pixel_axes(fig, x, y, w, h):
    """Axes placed in pixels from the figure's lower left corner (frames shown at their own size stay sharp)."""
    W, H = fig.bbox.width, fig.bbox.height
    return fig.add_axes((x / W, y / H, w / W, h / H))


def type_legend(ax, n_types, **kw):
    """A legend of the cell colours of the rendered frames."""
    from matplotlib.patches import Patch

    from tissue_env.envs.core import COLOURS

    handles = [Patch(facecolor=COLOURS[i] / 255, edgecolor="0.2", label=TYPE_NAMES[i]) for i in range(n_types)]
    return ax.legend(handles=handles, **kw)


def invasion_gif(path, seed, fps=6, hold=8):
    """The README's animation (see the module note); returns what it drew."""
    from matplotlib.animation import PillowWriter

    from agents import ConstantDose

    plt = _pyplot()
    runs = {"no therapy": episode(DEFAULT_TASK, lambda c: ConstantDose(c, [0.0] * len(c.therapies)), seed),
            "constant dose (raise_a0 = 1)": episode(
                DEFAULT_TASK, lambda c: ConstantDose(c, [1.0] + [0.0] * (len(c.therapies) - 1)), seed)}
    colours = {"no therapy": "0.35", "constant dose (raise_a0 = 1)": "tab:green"}
    length = max(len(r["step"]) for r in runs.values())
    size = runs["no therapy"]["frames"][0].shape[0]
    fig = plt.figure(figsize=((2 * size + 48) / 80, (size + 344) / 80), dpi=80)
    fig.suptitle("A mutant invasion, untreated and treated\n(tissue_env/Therapy-v0, the same patient twice)",
                 fontsize=11, y=1 - 6 / fig.bbox.height)
    images, titles, lines, dots = [], [], [], []
    ax_f = pixel_axes(fig, 64, 48, 2 * size - 32, 160)
    for j, (label, r) in enumerate(runs.items()):
        ax = pixel_axes(fig, 16 + j * (size + 16), 248, size, size)
        images.append(ax.imshow(r["frames"][0], interpolation="nearest"))
        titles.append(ax.set_title(label, fontsize=9, color=colours[label]))
        ax.set_xticks([])
        ax.set_yticks([])
        ax_f.plot(r["step"], r["f"], color=colours[label], lw=0.8, alpha=0.25)
        lines.append(ax_f.plot([], [], color=colours[label], lw=2, label=label)[0])
        dots.append(ax_f.plot([], [], "o", color=colours[label], ms=5)[0])
    type_legend(fig, 2, loc="center", bbox_to_anchor=(0.5, 232 / fig.bbox.height), ncol=2, fontsize=9,
                frameon=False)
    ax_f.set_xlim(0, length - 1)
    ax_f.set_ylim(0, 1)
    ax_f.set_xlabel("control step (1 time unit each)")
    ax_f.set_ylabel("mutant fraction f")
    ax_f.legend(loc="upper left", fontsize=8)
    ax_f.grid(alpha=0.3)
    writer = PillowWriter(fps=fps)
    with writer.saving(fig, str(path), dpi=80):
        for i in list(range(length)) + [length - 1] * hold:
            for j, r in enumerate(runs.values()):
                k = min(i, len(r["step"]) - 1)
                images[j].set_data(r["frames"][k])
                end = f": {ENDINGS.get(r['reason'], r['reason'])}" if k == len(r["step"]) - 1 else ""
                titles[j].set_text(f"{list(runs)[j]}\nstep {r['step'][k]}, f = {r['f'][k]:.2f}{end}")
                lines[j].set_data(r["step"][: k + 1], r["f"][: k + 1])
                dots[j].set_data([r["step"][k]], [r["f"][k]])
            writer.grab_frame()
    plt.close(fig)
    return {label: (r["reason"], len(r["step"]) - 1, r["return"]) for label, r in runs.items()}


def limit_curve(name, rec):
    """(values, label, bound, bound label) of what the task limits, or None."""
    cfg = rec["config"]
    if name == "toxicity":
        return rec["toxicity"], "toxicity / limit", 1.0, "dose-limiting toxicity"
    if name == "collateral":
        return np.asarray(rec["n"], float) / cfg.n0, "N / n0 (tissue size)", cfg.n_bounds[0], "collapse"
    if name == "hidden":
        return rec["resident_loss"], "resident loss", None, None
    return None


def task_picture(name, path, seed, command=""):
    """One task card's picture (see the module note); returns what it drew."""
    from agents import ConstantDose, reference_policy
    from tissue_env.envs import env_id

    plt = _pyplot()
    task = env_id(name)
    ref = episode(task, lambda c: reference_policy(task, c), seed)
    none = episode(task, lambda c: ConstantDose(c, [0.0] * len(c.therapies)), seed)
    cfg = ref["config"]
    agent_name = type(reference_policy(task, cfg)).__name__
    last = len(ref["step"]) - 1
    shots = sorted({int(round(last * q)) for q in (0, 1 / 3, 2 / 3, 1)})
    size = ref["frames"][0].shape[0]
    width, gap = len(shots) * size + (len(shots) - 1) * 16 + 40, 16
    fig = plt.figure(figsize=(width / 100, (size + 420) / 100), dpi=100)
    variant = f", mutant advantage in {ref['variant']}" if name == "hidden" and ref["variant"] else ""
    fig.suptitle(f"{task.split('/')[1]}: reference policy {agent_name}, patient seed {seed}{variant}\n"
                 f"outcome {ref['reason']} at step {ref['step'][-1]}, return {ref['return']:.1f}  "
                 f"(no therapy: {none['reason']} at step {none['step'][-1]}, return {none['return']:.1f})",
                 fontsize=10, y=1 - 8 / fig.bbox.height)
    for j, s in enumerate(shots):
        ax = pixel_axes(fig, 20 + j * (size + gap), 330, size, size)
        ax.imshow(ref["frames"][s], interpolation="nearest")
        ax.set_title(f"step {ref['step'][s]}: f = {ref['f'][s]:.2f}", fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
    type_legend(fig, cfg.n_types, loc="center", bbox_to_anchor=(0.5, 312 / fig.bbox.height), ncol=cfg.n_types,
                fontsize=9, frameon=False)
    plot_w = (width - 70 - 80 - 20) // 2
    ax_f = pixel_axes(fig, 70, 52, plot_w, 220)
    ax_f.plot(none["step"], none["f"], "--", color="0.45", label="no therapy")
    ax_f.plot(ref["step"], ref["f"], color="tab:red", lw=2, label="reference: tumour fraction")
    if cfg.n_types > 2:
        ax_f.plot(ref["step"], ref["f_m"], color="tab:orange", lw=1, label="reference: sensitive")
        ax_f.plot(ref["step"], ref["f_x"], color="tab:purple", lw=1, label="reference: resistant")
        ax_f.axhline(cfg.progression, color="k", lw=0.8, ls=":", label="progression")
    ax_f.set_ylim(0, 1)
    ax_f.set_xlabel("control step")
    ax_f.set_ylabel("fraction of the tissue")
    ax_f.set_title("tumour", fontsize=9)
    ax_d = pixel_axes(fig, 70 + plot_w + 80, 52, plot_w, 220)
    doses = np.array(ref["doses"])
    for i, th in enumerate(ref["names"]):
        ax_d.step(ref["step"], doses[:, i], where="pre", lw=1.5, label=f"dose {th}")
    lim = limit_curve(name, ref)
    top = 1.05
    if lim is not None:
        values, label, bound, bound_label = lim
        ax_d.plot(ref["step"], values, color="k", lw=1.5, label=label)
        top = max(top, np.nanmax(values) * 1.08)
        if bound is not None:
            ax_d.axhline(bound, color="k", lw=1, ls="--", label=bound_label)
    ax_d.set_ylim(0, top)
    ax_d.set_xlabel("control step")
    ax_d.set_ylabel("dose" + (f", {lim[1]}" if lim else ""))
    ax_d.set_title("what the reference policy did", fontsize=9)
    for ax in (ax_f, ax_d):
        ax.set_xlim(0, max(last, none["step"][-1]))
        for s in shots:
            ax.axvline(ref["step"][s], color="0.7", lw=0.6)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    fig.savefig(path, metadata={"Description": command})
    plt.close(fig)
    return {"reference": (ref["reason"], ref["step"][-1], ref["return"]),
            "no therapy": (none["reason"], none["step"][-1], none["return"])}


def parse_args(argv=None):
    ap = cli.parser(__doc__, out="docs/img")
    ap.add_argument("--seed", type=int, default=100_000, help="the patient (default: the first test seed)")
    ap.add_argument("--tasks", default=",".join(TASKS), help="task pictures to draw ('' for none)")
    ap.add_argument("--no-gif", action="store_true", help="skip the README animation")
    return cli.parse(ap, SCRIPT, argv)


def run_study(args):
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    c0 = time.perf_counter()
    jobs = ([] if args.no_gif else ["invasion"]) + [t for t in args.tasks.split(",") if t]
    bad = [t for t in jobs if t != "invasion" and t not in TASKS]
    if bad:
        raise ValueError(f"--tasks {bad} invalid; allowed: {list(TASKS)}")
    for job in report.progress(jobs, "pictures", unit="picture"):
        if job == "invasion":
            path = out / "invasion.gif"
            drew = invasion_gif(path, args.seed)
        else:
            path = out / f"task_{job}.png"
            drew = task_picture(job, path, args.seed, command=args.command)
        what = "; ".join(f"{k}: {r} at step {s}, return {g:.1f}" for k, (r, s, g) in drew.items())
        report.say(f"wrote {path} ({path.stat().st_size / 1024:.0f} KiB): {what}")
    report.say(f"{time.perf_counter() - c0:.0f} s")


def main(argv=None):
    run_study(parse_args(argv))


if __name__ == "__main__":
    main()
