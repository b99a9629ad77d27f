"""The files of one zoo training run while it trains, and how a run resumes from them
(:class:`ZooRun`), the rescoring of its best checkpoints (:func:`rescore`) and the check that a run has
already finished (:func:`_finished`).  Used by :mod:`tissue_env.training.zoo`; every file is written to a
temporary name and renamed (:mod:`tissue_env._files`)."""
from __future__ import annotations

import json
import math
import shutil
import time

import numpy as np

from tissue_env.evaluation import evaluate, t_interval


class ZooRunWarning(RuntimeWarning):
    """A run's saved state (``progress.json``, a checkpoint) was unreadable: the run falls back to an earlier
    checkpoint or starts again; the message names the file."""


def _warn(msg):
    import warnings

    warnings.warn(msg, ZooRunWarning, stacklevel=3)


def _finite_number(x):
    """A JSON number that is a finite float (a 400-digit integer overflows ``float``: not one)."""
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        return False
    try:
        return math.isfinite(float(x))
    except OverflowError:
        return False


def _curve_ok(curve):
    return isinstance(curve, list) and all(
        isinstance(c, dict) and isinstance(c.get("steps"), int) and not isinstance(c.get("steps"), bool)
        and all(_finite_number(c.get(k)) for k in ("mean", "lo", "hi"))
        for c in curve) and [c["steps"] for c in curve] == sorted({c["steps"] for c in curve})


class ZooRun:
    """One training run's files in ``<run>/checkpoints/``: at every curve point of ``N`` env steps the
    checkpoint ``m_<N>.zip`` (+ ``m_<N>_vecnormalize.pkl`` behind VecNormalize, ``replay_buffer_<N>.pkl``
    for an off-policy algorithm), each written to a temporary name and renamed, and then ``progress.json``
    (the curve so far, the wall time spent and every resume), likewise: ``progress.json`` is the commit
    record, so a run killed at any point resumes from the last point it names (files of a later point that
    it does not name are written again).  A checkpoint that does not load (corrupt, truncated, missing) is
    passed over, with a :class:`ZooRunWarning` naming the file, for the point before it (the curve is cut
    there); an unreadable ``progress.json`` (or none left to resume from) starts the run again, with the
    same warning.  Runs saved before this layout (``latest.zip``, ``best.zip``) still resume.  A resume is
    recorded with its step and, for an off-policy run, whether its replay buffer came back (the buffer is
    not committed with a checkpoint: a run resumed on another machine starts it empty).

    Trust (docs/trust.md): the checkpoints are SB3 zips and pickles (VecNormalize, replay buffer), which
    run code when loaded: a run folder is this package's own working state and must be trusted."""

    def __init__(self, out, Algo, env_id, seeds, norm, state=None):
        self.out, self.Algo, self.env_id, self.seeds, self.norm = out, Algo, env_id, seeds, norm
        self.state = out if state is None else state   # where the unfinished run's files live
        self.ckpt = self.state / "checkpoints"
        self.progress = self.state / "progress.json"
        self.curve, self.wall, self.resumes = [], 0.0, []
        self.started = time.perf_counter()
        saved = self._read_progress()
        if saved is None:
            self._clear()
        else:
            self.curve, self.wall, self.resumes = saved["curve"], float(saved["wall_s"]), saved["resumes"]
        self.ckpt.mkdir(parents=True, exist_ok=True)
        for tmp in self.ckpt.glob(".*.tmp*"):   # a write a kill left unfinished
            tmp.unlink(missing_ok=True)

    def _read_progress(self):
        if not self.progress.exists():
            return None
        try:
            saved = json.loads(self.progress.read_text())
            ok = (isinstance(saved, dict) and _curve_ok(saved.get("curve"))
                  and _finite_number(saved.get("wall_s", 0.0)) and isinstance(saved.get("resumes", []), list))
        except (OSError, ValueError) as e:
            ok, saved = False, f"{type(e).__name__}: {str(e)[:80]}"
        if not ok:
            _warn(f"{self.progress} is unreadable or malformed ({saved!s:.80}): the run starts again from step 0")
            return None
        if saved["curve"] and not any(self.ckpt.glob("*.zip")):
            _warn(f"{self.progress} names {len(saved['curve'])} curve points but {self.ckpt} holds no checkpoint: "
                  f"the run starts again from step 0")
            return None
        return {"curve": saved["curve"], "wall_s": saved.get("wall_s", 0.0), "resumes": saved.get("resumes", [])}

    def _clear(self):
        self.curve, self.wall, self.resumes = [], 0.0, []
        if self.ckpt.exists():
            shutil.rmtree(self.ckpt, ignore_errors=True)
        self.progress.unlink(missing_ok=True)

    def model_steps(self):
        return self.curve[-1]["steps"] if self.curve else 0

    def _files(self, stem):
        """A checkpoint's model and, behind VecNormalize, statistics file."""
        return self.ckpt / f"{stem}.zip", (self.ckpt / f"{stem}_vecnormalize.pkl" if self.norm else None)

    def _candidates(self):
        """(curve length, stem) of every checkpoint a resume may start from, newest first (the legacy
        ``latest.zip`` stands for the newest point when that point has no ``m_<N>.zip``)."""
        out = []
        for i in range(len(self.curve) - 1, -1, -1):
            stem = f"m_{self.curve[i]['steps']}"
            if i == len(self.curve) - 1 and not self._files(stem)[0].exists() and (self.ckpt / "latest.zip").exists():
                stem = "latest"
            out.append((i + 1, stem))
        return out

    def resume(self, venv):
        """The model to resume (its VecNormalize around ``venv``, its replay buffer where kept), from the
        newest checkpoint that loads; None when there is none (the run starts again: ``curve`` emptied).
        Points after the checkpoint resumed from are cut from the curve, each passed-over file warned of."""
        from stable_baselines3.common.vec_env import VecNormalize

        from tissue_env._files import check_model_zip as _check_zip

        for n, stem in self._candidates():
            zp, vp = self._files(stem)
            where = zp
            try:
                if not zp.exists():
                    raise FileNotFoundError("no such file")
                _check_zip(zp)
                v = venv
                if vp is not None:
                    where = vp
                    v = VecNormalize.load(str(vp), venv)   # the run's own file (trusted: docs/trust.md)
                    where = zp
                model = self.Algo.load(zp, env=v, device="cpu")
            except Exception as e:   # noqa: BLE001  any unreadable checkpoint: the one before it
                _warn(f"{where}: cannot resume from it ({type(e).__name__}: {str(e)[:120]}); falling back to the "
                      f"checkpoint before it")
                continue
            if n < len(self.curve):
                _warn(f"{self.progress}: resuming from {zp.name} at {self.curve[n - 1]['steps']} env steps; the "
                      f"{len(self.curve) - n} later curve point(s) are trained again")
                self.curve = self.curve[:n]
            resume = {"steps": int(model.num_timesteps)}
            if hasattr(model, "load_replay_buffer"):
                buffer = self.ckpt / (f"replay_buffer_{self.curve[-1]['steps']}.pkl" if stem != "latest"
                                      else "latest_replay_buffer.pkl")
                resume["replay_buffer"] = False
                if buffer.exists():
                    try:
                        model.load_replay_buffer(buffer)   # the run's own file (trusted: docs/trust.md)
                        resume["replay_buffer"] = True
                    except Exception as e:   # noqa: BLE001  a truncated buffer: SAC refills it
                        _warn(f"{buffer}: cannot be read ({type(e).__name__}: {str(e)[:80]}); the run resumes "
                              f"with an empty replay buffer")
            self.resumes.append(resume)
            return model
        if self.curve:
            _warn(f"{self.ckpt}: no checkpoint of the {len(self.curve)} curve point(s) in {self.progress} loads: "
                  f"the run starts again from step 0")
        self._clear()
        self.ckpt.mkdir(parents=True, exist_ok=True)
        return None

    def best_stem(self):
        """The stem of the best curve point's checkpoint (ties: the earlier point): ``m_<N>``, or the legacy
        ``best`` where that point has none."""
        best = max(self.curve, key=lambda c: c["mean"])
        stem = f"m_{best['steps']}"
        return stem if self._files(stem)[0].exists() else "best"

    def last_stem(self):
        stem = f"m_{self.curve[-1]['steps']}"
        return stem if self._files(stem)[0].exists() else "latest"

    def agent(self, model, venv):
        if not self.norm:
            return model
        from tissue_env.evaluation import NormalizedObservations
        from tissue_env.training import obs_norm

        return NormalizedObservations(model, **obs_norm(venv))

    def load(self, stem):
        """The agent of a kept checkpoint (``<stem>.zip``, with its frozen observation statistics)."""
        model = self.Algo.load(self.ckpt / f"{stem}.zip", device="cpu")
        if not self.norm:
            return model
        from tissue_env.evaluation import NormalizedObservations

        return NormalizedObservations(model, **self.stats(stem))

    def stats(self, stem):
        """The frozen observation statistics of checkpoint ``stem`` (``obs_norm``'s JSON)."""
        import pickle

        from tissue_env.training import obs_norm

        with open(self.ckpt / f"{stem}_vecnormalize.pkl", "rb") as fh:
            return obs_norm(pickle.load(fh))   # the run's own file, from _save (trusted: docs/trust.md)

    def _save(self, model, stem):
        from tissue_env._files import atomic_path

        zp, vp = self._files(stem)
        with atomic_path(zp) as tmp:
            model.save(tmp)
        if vp is not None:
            with atomic_path(vp) as tmp:
                model.get_vec_normalize_env().save(str(tmp))

    def point(self, model):
        """Checkpoint (``m_<steps>``, kept until the run ends for :func:`rescore` and as a fall-back), score on
        the validation seeds, then commit the point in ``progress.json`` (see the class docstring for why this
        order survives a kill anywhere)."""
        from tissue_env._files import atomic_path, write_json

        steps = int(model.num_timesteps)
        self._save(model, f"m_{steps}")
        buffer = None
        if hasattr(model, "save_replay_buffer"):
            buffer = self.ckpt / f"replay_buffer_{steps}.pkl"
            with atomic_path(buffer) as tmp:
                model.save_replay_buffer(tmp)
        iv = t_interval([r["return"] for r in evaluate(self.agent(model, model.get_vec_normalize_env()),
                                                        self.env_id, self.seeds)])
        self.curve.append({"steps": steps, "mean": iv.mean, "lo": iv.lo, "hi": iv.hi})
        now = time.perf_counter()
        self.wall += now - self.started
        self.started = now
        write_json(self.progress, {"curve": self.curve, "wall_s": self.wall, "resumes": self.resumes,
                                   "checkpoint": f"m_{steps}"})
        for old in self.ckpt.glob("*replay_buffer*.pkl"):   # the committed point's buffer is the one kept
            if old != buffer:
                old.unlink(missing_ok=True)


def rescore(run, k, seeds, replicates=1):
    """The second stage of a long run's checkpoint choice: the ``k`` curve points with the best means on the
    curve's validation seeds, each scored again on ``seeds`` (all the validation patients); the best mean there
    is chosen (ties: the earlier point).  A failure that ends one episode in 50 (toxicity's limit, ~-140 in one
    step) is seen by 30 patients less often than not; 100 see it in ~87 % of cases, and it shows in the mean.
    With ``replicates`` R > 1 every patient is played R times (noise replicates 0 to R-1 of
    :func:`tissue_env.evaluation.run_episode`, the same luck for every point), so the choice rides less on one
    draw of each patient's births and deaths; the interval is then over the patients' means.
    A point whose checkpoint was not kept (a run resumed from before points kept theirs) is scored from
    ``best.zip`` if it is the curve's best, else left out.

    :param run: the :class:`ZooRun` (its curve and checkpoints).
    :param k: how many of the curve's best points are scored again.
    :param seeds: the validation patients they are scored on.
    :param replicates: the noise replicates per patient (1: each patient's own episode).
    :returns: the chosen checkpoint's stem and steps, and every scored entry (``steps``, ``curve_mean``,
        ``mean``, ``lo``, ``hi``, ``outcomes``; ``replicates`` where R > 1).
    """
    from collections import Counter

    best = max(run.curve, key=lambda c: c["mean"])
    scored = []
    for c in sorted(run.curve, key=lambda c: (-c["mean"], c["steps"]))[:k]:
        stem = f"m_{c['steps']}"
        if not (run.ckpt / f"{stem}.zip").exists():
            if c is not best or not (run.ckpt / "best.zip").exists():
                continue
            stem = "best"
        recs = evaluate(run.load(stem), run.env_id, seeds, replicates=replicates)
        per_patient = np.mean(np.reshape([r["return"] for r in recs], (len(seeds), replicates)), axis=1)
        iv = t_interval(per_patient)
        entry = {"steps": c["steps"], "stem": stem, "curve_mean": c["mean"], "mean": iv.mean, "lo": iv.lo,
                 "hi": iv.hi, "outcomes": dict(Counter(r["outcome"] for r in recs))}
        if replicates > 1:
            entry["replicates"] = replicates
        scored.append(entry)
    pick = max(scored, key=lambda e: (e["mean"], -e["steps"]))
    return pick["stem"], pick["steps"], [{k: v for k, v in e.items() if k != "stem"} for e in scored]


def _finished(out, config, seed, want, norm):
    """The ``final.json`` of a run that already finished with this config (same algorithm, label, seed,
    budget, minimum, fidelity, hyper-parameters, protocol), its ``final.zip`` a whole zip; else None.

    :param out: the run's folder.
    :param config: the sweep run's config (``rescore``: the finished run must have been rescored, on
        ``rescore_replicates`` replicates per patient).
    :param seed: the training seed.
    :param want: the ``final.json`` entries that must match.
    :param norm: whether the run trains behind VecNormalize (its ``final.json`` then holds ``obs_norm``).
    :returns: the finished run's metadata, or None (train or resume it)."""
    from tissue_env._files import ModelFileError
    from tissue_env._files import check_model_zip as _check_zip

    fj = out / "final.json"
    if not fj.exists():
        return None
    try:
        meta = json.loads(fj.read_text())
    except (OSError, ValueError) as e:
        _warn(f"{fj} is unreadable ({type(e).__name__}: {str(e)[:80]}): the run is trained (or resumed) again")
        return None
    if not isinstance(meta, dict) or any(meta.get(k) != v for k, v in want.items()):
        return None
    sel = meta.get("selected") if isinstance(meta.get("selected"), dict) else {}
    if not _curve_ok(meta.get("curve")) or not meta["curve"] or (config.get("rescore") and (
            not sel.get("rescored") or sel.get("rescore_replicates", 1) != config.get("rescore_replicates", 1))):
        return None
    try:
        _check_zip(out / "final.zip")
    except ModelFileError as e:
        _warn(f"{e}: the run is trained (or resumed) again")
        return None
    if norm and not isinstance(meta.get("obs_norm"), dict):
        return None
    return meta
