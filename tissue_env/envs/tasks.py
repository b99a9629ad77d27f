"""The therapy tasks: scenes where no fixed dose is the answer.

Each task is a preset of :class:`~tissue_env.envs.config.TherapyConfig`
registered as ``tissue_env/<id>`` and described by a :class:`TaskCard`: what
the clinician faces, what the reward charges, how the episode ends, and the
trade-off that makes a constant dose fail.  ``python -m studies.tasks.discrimination``
measures each trade-off (the best constant dose of a grid against the task's
reference policy, on common seeds: results/discrimination.md); the reference
policies live in ``agents`` (``agents.reference_policy(task_id, config)``).

The trade-offs come from the model's own mechanics, not from arbitrary
penalties: a resistant clone that only the sensitive mutant holds back
(competition at fixed tissue area is zero-sum), a drug that builds up and
lingers (pharmacokinetics) with toxicity that accumulates and recovers,
residents shifted too (selectivity < 1 raises their death rate: ``N_ss =
N0 / a0``) and a resident tissue pushed across the rigidity transition, and
patients whose mutant carries its advantage in a different parameter, seen
only through biopsies.
"""
from __future__ import annotations

from dataclasses import dataclass

from ..sim.scenes import resident
from .clinic import PK, Biopsy, RewardWeights, Therapy, Toxicity, Variant, Variation


@dataclass(frozen=True)
class TaskCard:
    id: str
    line: str
    faces: str
    reward: str
    ends: str
    tradeoff: str
    reference: str

    def text(self):
        return (f"{self.id}: {self.line}\n\nWhat the clinician faces: {self.faces}\nReward: {self.reward}\n"
                f"Episode end: {self.ends}\nTrade-off: {self.tradeoff}\nReference policy: {self.reference}\n")


TASK_CARDS = {
    "resistance": TaskCard(
        id="TherapyResistance-v0",
        line="adaptive therapy: a resistant clone held back only by the untreated sensitive mutant; reward = time "
             "to progression",
        faces="a tumour (half the tissue) of drug-sensitive mutants (a0 = 0.65, drawn 0.5-0.8 per patient) with a "
              "few resistant cells (a0 = 0.97: slightly fitter than the residents, much less fit than untreated "
              "sensitive cells; not moved by the drug; more arise at division with probability 0.002) in a solid "
              "resident tissue (a0 = 1); one therapy lowers the sensitive mutant's p0 (selectivity 0.8: the "
              "residents' p0 drops by a fifth of that, which weakens them against the resistant clone). Exact "
              "observations (fractions of both tumour types).",
        reward="-1 for every control step after progression (the failure is charged to the horizon), minus 0.02 "
               "per unit dose: the return is minus the steps lost to progression.",
        ends="progression (tumour fraction >= 0.75), extinction of both tumour types, or the horizon (200).",
        tradeoff="a dose that kills sensitive cells frees their space for their neighbours, the resistant ones "
                 "among them, and weakens the residents (competitive release); only untreated sensitive cells "
                 "hold the resistant clone back, and untreated they progress within ~10 steps. Every constant dose "
                 "(the grid's best included) lets one of the two progress in most patients; treating only when the "
                 "burden nears progression keeps the sensitive population large and untreated most of the time.",
        reference="containment-style adaptive therapy (Zhang et al. 2017's on/off rule on the burden, with its "
                  "thresholds above the starting burden b0): full dose once the tumour fraction reaches 1.3 b0, "
                  "none once it has fallen to 1.1 b0.",
    ),
    "toxicity": TaskCard(
        id="TherapyToxicity-v0",
        line="pharmacokinetics and dose-limiting toxicity that differs between patients",
        faces="an a0 mutant (a0 = 0.8 +- 0.05) and one therapy whose doses fill a drug concentration (half-life "
              "~3 control steps, saturating effect); toxicity accumulates from the concentration and recovers "
              "(tau = 5); patients differ in toxicity sensitivity (x0.6-1.6). The agent sees the effect level and the "
              "toxicity.",
        reward="-(tumour fraction + 0.02 dose) per step; dose-limiting toxicity (T > limit) and fixation are charged "
               "to the horizon.",
        ends="extinction, toxicity, fixation (0.95), collapse, or the horizon (150).",
        tradeoff="full dose reaches the toxicity limit within a few steps; a constant dose safe for the most "
                 "sensitive patient kills slowly in the others and builds up slowly in all.",
        reference="a loading dose, then maintenance dosing that keeps the observed toxicity under a margin below its "
                  "limit (dose = what the recovery removes), until extinction.",
    ),
    "collateral": TaskCard(
        id="TherapyCollateral-v0",
        line="collateral damage: the tumour-killing dose also shrinks the resident tissue, and how far it can go "
             "before the tissue collapses differs between patients",
        faces="an a0 mutant (a0 = 0.7, +-0.02) at 15 % of a solid resident tissue (p0 = 3.3) whose preferred cell "
              "area a0 differs between patients by a factor 0.85-1.15 (on every cell type); raise_a0 (+1.0 to the "
              "mutant's a0) and lower_p0 (-0.2 to its p0) act on the mutant with selectivity 0.65, so the residents "
              "get 35 % of the shift (raise_a0 at full dose raises their a0 by 0.35, and the tissue shrinks towards "
              "N_ss = n0 / a0); protect raises the residents' p0 only (+0.6: towards the liquid side of the rigidity "
              "transition, where the a0 mutant's advantage fades) at the price of solidity. Exact observations "
              "(fractions, N / n0, per-type mean area, perimeter, shape index and pressure).",
        reward="-(tumour fraction + 0.02 per unit dose + 2 x resident loss + 2 x fluidity) per step, resident loss = "
               "max(0, 1 - N_r / N_r0), fluidity = the residents' mean shape index above 3.81 (ramp over 0.05); "
               "fixation and collapse are charged 5.06 (the largest per-step payment) per remaining step.",
        ends="extinction of the tumour, fixation (0.95), collapse (N / n0 below 0.75 or above 2), or the horizon "
             "(150).",
        tradeoff="only a strong raise_a0 dose kills the tumour fast, and its side effect shrinks the residents: the "
                 "tissue collapses once their a0 plus 0.35 x dose passes ~1 / 0.75, i.e. at a dose that depends on "
                 "the patient's own a0 (about 0.4 for the largest, 1 for the smallest). A constant dose safe for "
                 "every patient cures most of them slowly and needs protect (fluidity) to do it; a stronger one "
                 "collapses the tissue of some (measured: results/discrimination.md).",
        reference="read the residents' preferred area from their observed mean area, perimeter and pressure "
                  "(P = -K (a - a0) - Gamma p (p - p0) / (2 a) solved for a0, less the shift of the last doses; "
                  "within ~0.01 of the patient's a0 from the first step) and dose raise_a0 at the largest level "
                  "whose predicted N_ss / n0 = 1 / a0 stays 0.05 above the collapse bound, scaled down further "
                  "when the observed N / n0 comes within 0.05 of the bound; lower_p0 at full dose, protect at 0.8.",
    ),
    "hidden": TaskCard(
        id="TherapyHidden-v0",
        line="hidden phenotype seen through biopsies: the mutant's advantage is in a0 or in p0, and each targeted "
             "therapy only works on its own",
        faces="each patient's mutant carries its advantage either in a smaller preferred area (a0 - 0.15..0.3) or in "
              "a larger preferred perimeter (p0 + 0.35..0.55); raise_a0 is selective against the a0 mutant only and "
              "lower_p0 against the p0 mutant only: the wrong one misses the mutant and shifts the residents (harm "
              "to them, and a weaker resident population the mutant outgrows faster). The agent sees a noisy burden "
              "marker every step and a biopsy of 30 cells every 5 "
              "steps, one step late: fractions, noisy areas, perimeters, shape indices.",
        reward="-(tumour fraction + 0.02 dose + resident loss) per step; fixation and collapse charged to the "
               "horizon.",
        ends="extinction, fixation, collapse, or the horizon (150).",
        tradeoff="a constant must dose both therapies (paying the wrong one's harm every step) or gamble on one "
                 "phenotype; inferring the phenotype from morphology (measured: in this solid tissue a0 mutants are "
                 "smaller than the residents and p0 mutants larger; their shape index gap is within the biopsy "
                 "noise) lets a policy give only the right one.",
        reference="infer the phenotype from the mutant-minus-resident area gap of the biopsies taken before "
                  "treatment, choose the matching therapy, and dose it at the cheapest level at which the "
                  "no-growth-mixture predictor, run on the inferred phenotype, predicts s <= -0.1.",
    ),
}


def task_presets():
    """{preset name: TherapyConfig fields} of the tasks."""
    sol = resident("solid")
    return {
        "resistance": dict(
            n0=100, resident=sol, mutant=sol.replace(a0=0.65), resistant=sol.replace(a0=0.97), f0=0.5,
            f_resistant=0.05, mutation_rate=0.002,
            therapies=(Therapy("lower_p0", {"p0": -1.6}, selectivity=0.8, cost=0.02),),
            horizon=200, progression=0.75, f_max=0.95,
            reward=RewardWeights(fraction=0.0, dose=1.0, failure=1.0),
            variation=Variation(variants=(Variant("m", {"a0": (-0.15, 0.15)}),), spread=0.05, params=("a0", "p0")),
        ),
        "toxicity": dict(
            n0=100, resident=sol, mutant=sol.replace(a0=0.8), f0=0.2,
            therapies=(Therapy("raise_a0", {"a0": 0.8}, selectivity=0.9, cost=0.02, toxicity=0.1),),
            pk=PK(tau=4.0, ec50=1.0), toxicity=Toxicity(limit=1.0, tau=5.0), horizon=150,
            reward=RewardWeights(fraction=1.0, dose=1.0),
            variation=Variation(variants=(Variant("a0", {"a0": (-0.05, 0.05)}),), toxicity_gain=(0.6, 1.6)),
        ),
        "collateral": dict(
            n0=100, resident=sol, mutant=sol.replace(a0=0.7), f0=0.15,
            therapies=(Therapy("raise_a0", {"a0": 1.0}, selectivity=0.65, cost=0.02),
                       Therapy("lower_p0", {"p0": -0.2}, selectivity=0.65, cost=0.02),
                       Therapy("protect", {"p0": 0.6}, selectivity=1.0, cost=0.02, acts_on="resident")),
            horizon=150, n_bounds=(0.75, 2.0),
            reward=RewardWeights(fraction=1.0, dose=1.0, resident_loss=2.0, solidity=2.0),
            variation=Variation(variants=(Variant("a0", {"a0": (-0.02, 0.02)}),), spread=0.15, params=("a0",)),
        ),
        "hidden": dict(
            n0=100, resident=sol, mutant=sol, f0=0.2,
            therapies=(Therapy("raise_a0", {"a0": 0.5}, selectivity=0.9, cost=0.02, target="a0"),
                       Therapy("lower_p0", {"p0": -0.8}, selectivity=0.9, cost=0.02, target="p0")),
            horizon=150, observation="biopsy", biopsy=Biopsy(every=5, cells=30, delay=1),
            reward=RewardWeights(fraction=1.0, dose=1.0, resident_loss=1.0),
            variation=Variation(variants=(Variant("a0", {"a0": (-0.3, -0.15)}), Variant("p0", {"p0": (0.35, 0.55)})),
                                spread=0.05, params=("a0", "p0")),
        ),
    }
