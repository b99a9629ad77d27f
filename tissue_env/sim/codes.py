"""Every number the compiled kernels hand back to Python, named once.

Three kinds:

* **status**: what a kernel call (``run_steps``, ``ensure_delaunay``,
  ``insert``/``remove``, ``apply_events``) returns;
* **counter slots**: the positions of the ``counts`` int64 array through which
  a kernel reports how many flips, births, deaths, ... it did (``N_COUNTS``
  slots; the driver zeroes it before each call);
* **rebuild reasons**: why a kernel asked for a global rebuild (written in
  ``counts[C_REASON]``); a division or death's local update adds
  ``EVENT_REASON`` to the reason of the flip repair that failed.

Kernels import the names (numba freezes module constants at compile time;
this module is part of the kernel source stamp, so a change here selects a
fresh numba cache, see ``_jit``).  Python turns a status into an error through
the table in :mod:`.driver`.
"""

# ---- status ---------------------------------------------------------------
OK = 0
NEED_REBUILD = 1      # the kept triangulation could not be repaired locally: rebuild globally, then go on
BLOWUP = 2            # a cell moved more than the displacement bound, or to a non-finite position
NEED_GROW = 5         # growth: the arrays must grow before this step's events fit
TOO_MANY = 6          # growth: the cell number would pass max_cells
TOO_FEW = 7           # growth: a death would leave fewer cells than the triangulation supports
TOO_MANY_EVENTS = 8   # growth: more births and deaths in one step than the event buffer holds

STATUS = {OK: "ok", NEED_REBUILD: "need_rebuild", BLOWUP: "blowup", NEED_GROW: "need_grow",
          TOO_MANY: "too_many", TOO_FEW: "too_few", TOO_MANY_EVENTS: "too_many_events"}

# ---- counter slots of ``counts`` ---------------------------------------------
C_FLIPS = 0              # edge flips of the Lawson repair
C_TOUCHED = 1            # entries of the "touched" list (an overflow marker above its capacity)
C_REASON = 2             # the rebuild reason (below) when the status is NEED_REBUILD
C_REFINED = 3            # steps redone as 2, 4, ... substeps: a move past the displacement bound, or untrackable
C_BIRTHS = 4
C_DEATHS = 5
C_ADAPTIVE_STEPS = 6     # steps rescued by adaptive substeps (rescue.adaptive_step)
C_ADAPTIVE_SUBSTEPS = 7  # ... and the substeps they took
C_MUTATIONS = 8          # daughters whose type changed at division
C_STEP_FLIPS = 9         # flips of the current step (all its repairs), against the flip budget
C_FLIP_CELL = 10         # the two cells of the last edge flipped (the flip budget's error names them)
C_FLIP_CELL2 = 11
C_TRACKED = 12           # steps whose move inverted a triangle, repaired along the move (tracking.tracked_repair)
N_COUNTS = 13

# the stats entries the driver adds the counters to (Tissue.stats), slot -> key
COUNTED = {C_FLIPS: "flips", C_REFINED: "refined_steps", C_BIRTHS: "births", C_DEATHS: "deaths",
           C_MUTATIONS: "mutations", C_TRACKED: "tracked_steps", C_ADAPTIVE_STEPS: "adaptive_steps",
           C_ADAPTIVE_SUBSTEPS: "adaptive_substeps"}

# ---- rebuild reasons (counts[C_REASON]) ---------------------------------------
R_UNKNOWN = 0
R_NONCONVEX = 1          # a flip was asked of a non-convex quadrilateral
R_FLIP_BUDGET = 2        # a step's flips passed the flip budget: an error (driver.py), not a rebuild
R_INVERTED = 3           # a triangle inverted after a move
R_PRETEST_OVERFLOW = 4   # the circumcircle pre-test's stack overflowed
R_FLIP_STACK = 5         # the Lawson repair's stack of edges to test overflowed
EVENT_REASON = 10        # added by a division/death's local update to the reason of its failed repair
R_STILL_INVERTING = 14   # a step ended early: still inverting after 1024 substeps

REASONS = {R_UNKNOWN: "unknown", R_NONCONVEX: "flip of a non-convex quad",
           R_FLIP_BUDGET: "flip budget of the step exceeded", R_INVERTED: "inverted triangle after a move",
           R_PRETEST_OVERFLOW: "pre-test stack overflow", R_FLIP_STACK: "flip stack overflow",
           EVENT_REASON + R_UNKNOWN: "division/death: local update failed",
           EVENT_REASON + R_NONCONVEX: "division/death: flip of a non-convex quad",
           EVENT_REASON + R_FLIP_BUDGET: "division/death: flip budget exceeded",
           EVENT_REASON + R_INVERTED: "division/death: inverted triangle",
           EVENT_REASON + R_FLIP_STACK: "division/death: flip stack overflow",
           R_STILL_INVERTING: "step ended early: still inverting after 1024 substeps"}


def is_event_reason(reason: int) -> bool:
    """A rebuild asked for by a division or death's local update (not the mechanics' fault)."""
    return EVENT_REASON <= reason <= EVENT_REASON + R_INVERTED or reason == EVENT_REASON + R_FLIP_STACK


def is_flip_budget(reason: int) -> bool:
    """The step's flips passed the flip budget (in the mechanics' repair or a division/death's)."""
    return reason in (R_FLIP_BUDGET, EVENT_REASON + R_FLIP_BUDGET)


def reason_text(reason: int) -> str:
    return REASONS.get(int(reason), "unknown")
