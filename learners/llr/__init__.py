"""Batched local linear regression (LLR), the approximator of MLAC and SAC.

The design note (``docs/design.md``, "LLR approximator") gives the steps below.

One memory per experiment, all of them in one set of arrays (batch axis first):

- ``X (B, N, d)`` sample inputs (a view of ``XT (B, d, N)``, the column-major layout the
  distance loops vectorise over), ``Y (B, N, m)`` sample outputs,
- ``score (B, N)`` redundancy scores, ``trace (B, N)`` eligibility traces,
- ``fill (B,)`` the number of samples held, ``last (B,)`` the slot of the last insertion
  (−1 before the first one).

Only the first ``fill[b]`` slots of row b are ever read. Every batched operation loops over the
rows inside one compiled (numba) function; row b reads and writes row b alone, and no result
depends on how many rows there are, so a B = 50 call equals fifty B = 1 calls bit for bit.

Semantics (``docs/design.md``, "LLR approximator"), with the choices the note leaves open:

Query at q (``LLR.query``):
  1. Empty memory: output 0, gradient 0, no neighbours.
  2. Distance Σ_j |W_j (q_j − x_ij)| (summed over j in order), the difference of every
     wrapping column wrapped to (−π, π] first: one ±2π shift (exact) when that lands in
     (−π, π], else a − 2π·ceil((a − π) / 2π). The map of ``bench.types.wrap_angle`` up to the
     last bit, and valid for queries outside (−π, π] (the critic is queried at the model's
     unwrapped prediction).
  3. The K' = min(fill, K) nearest samples, ordered by (distance, slot): ties go to the lower
     slot. (Found by a scan of the memory or, for large memories of an angle and a second
     input, through a spatial index with the same result: :mod:`learners.llr.index`.)
  4. Regressors [x_i, 1]; a wrapping column becomes wrap(x_ij − q_j) and the query's coordinate
     0 there (the fit is centred on the query). Non-wrapping columns stay raw. The fit is the
     least-squares solution: when every column varies and none is nearly collinear with the
     others (``_fit_beta``), from the centred normal equations by Cholesky (the unique
     solution, to rounding); otherwise the minimum-norm solution with the semantics of
     ``np.linalg.lstsq`` (singular values ≤ eps·max(K', d+1)·σ_max count as zero), computed by
     Householder QR and a one-sided Jacobi SVD of R written out here (``_lstsq_rows``; LAPACK
     through numba costs more than the whole fit). The process model's saturated actions (a
     constant column) take the second path.
  5. Robust fallback (``robust=True``): q must lie *strictly* inside the axis-aligned bounding
     box of its neighbours' inputs, in the local coordinates of step 4 (wrapping columns as
     wrapped differences to the query, which sits at 0). Otherwise the output is the nearest
     neighbour's output, the gradient 0, and that one sample is the neighbour set. The test
     runs before step 6 (as in libacrl), so one or two samples give the fallback as well.
  6. If K' < d + 1: output 0, gradient 0 (β = 0, as libacrl). Otherwise output [q', 1] β and
     gradient β without the bias row. Centring shifts the angle coordinate only, so the
     gradient is the slope of the local model in the original inputs: ∂ŷ/∂x_j = β_j.

  Besides output and gradient a query returns the neighbour set, each neighbour's local-fit
  value (row i of A β; its own output under the fallback; 0 if K' < d + 1) and its redundancy
  measure s_i: the distance (``score="distance"``) or ‖y_i − ŷ_i‖² (``score="misfit"``; 0 under
  the fallback, where the fit is the sample itself).

Insert (x, y) (``LLR.insert``):
  1. Query at x; every neighbour's output becomes its local-fit value (smoothing). With
     K' < d + 1 the fit is 0, so those neighbours are set to 0, as in libacrl.
  2. Neighbour scores m_i ← c m_i + (1 − c) s_i, c = ``score_decay`` (0.95).
  3. New score: the mean neighbour distance (‖x‖₂ if the memory is empty), or ‖ŷ(x) − y‖².
  4. Slot: the next free one while not full, else the lowest score (lowest slot on ties),
     taken after step 2.
  5. Write x, y, the score, trace 0; ``last`` = slot.

Update (err, x, y) (``LLR.update``), the note's steps 1–4:
  1. e ← γλ e (``trace_decay``) on every sample.
  2. Query at x; e_i ← 1 on its neighbours, except slot ``last`` (the previous insertion).
  3. Insert (x, y); the new slot's trace ← 1.
  4. Every sample: y_i ← clip(y_i + (e_i err) α, low, high).

The query at x of steps 2 and 3 is one query (the memory does not change in between). A caller
that already holds the query at x on the current memory may pass it (``query=``): it is reused
only if the memory has not changed since and the points are the same, else it is recomputed.
``query_many`` answers several point sets in one pass over the rows.

Numerics: no BLAS or LAPACK and no reduction over rows, so nothing depends on B; the kernels
are compiled with ``cache=True`` (the first process compiles, later ones load the cache).

Modules, each calling only those above it: :mod:`~learners.llr.angles` (the wrap),
:mod:`~learners.llr.search` (distances and the K nearest by scan), :mod:`~learners.llr.index`
(the spatial index), :mod:`~learners.llr.scratch` (the queries' scratch arrays),
:mod:`~learners.llr.fit` (steps 4–6), :mod:`~learners.llr.query` (steps 1–6),
:mod:`~learners.llr.update` (insert and update), :mod:`~learners.llr.memory` (one row of a
memory, for the learners' row kernels), :mod:`~learners.llr.approximator` (the classes).
"""

from learners.llr.approximator import LLR, LLRQueries, LLRQuery, LLRSpec
from learners.llr.fit import EMPTY, FALLBACK, FIT, UNDERDETERMINED
from learners.llr.memory import Memory, Query, query_buffers, query_into, row_scratch, update_from

__all__ = ["EMPTY", "FALLBACK", "FIT", "LLR", "LLRQueries", "LLRQuery", "LLRSpec", "Memory",
           "Query", "UNDERDETERMINED", "query_buffers", "query_into", "row_scratch",
           "update_from"]
