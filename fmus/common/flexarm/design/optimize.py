"""Optimization of the structured fast gains (eqn 19, constant K1, K2) on linearized
sampled loops: the largest spectral radius over the design points is minimized.

The paper designs K1, K2 by LQ on the fast system (eqn 15) alone.  On this model that
is not enough: at 5 ms the slow laws with the measured tip position excite the first
flexible modes, and the loop is unstable already in continuous time (see the README).
Here the judge is the whole sampled closed loop (plant + controller, one sample
period) at the design points (:mod:`flexarm.design.linearize`), whose loop matrix
A0 + B_u [K1 K2] C is affine in the gains.  :func:`design_structured_gains` keeps the
paper's structure and minimizes the largest spectral radius over the equilibria (a
smooth log-sum-exp bound, L-BFGS with continuation, several starts, a small penalty on
the gain size); :func:`quick_design` is its few-seconds variant for one controller.
"""
from __future__ import annotations

import contextlib
import functools
import math
import os
import threading
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import NamedTuple, Sequence

import numpy as np
from scipy.optimize import minimize

from ..control import ControllerParams
from ..model import FlexibleArm
from ..params import ArmParams
from ..plant import substeps
from ..presets import DESIGNED_GAINS
from .linearize import LoopMatrices, robust_matrices, unmodelled_matrices
from .points import K_E_SET

__all__ = ["spectral_radius", "design_structured_gains", "nominal_lead", "quick_design",
           "design_for", "QUICK_ZERO_FALLBACK", "QuickSettings", "QUICK", "QUICK_BEFORE",
           "acting_part", "ActingPart", "design_threads", "cpu_quota"]

#: whether a quick design that ends unstable from the warm start runs again from zero
#: gains, per scheme.  Measured (python -m flexarm.design --scheme N --quick --set
#: T_s=0.01, docs/controller.md): scheme 1 with its k_P = 150 presets went from 1.006
#: to 0.9915 (9.0 s in all; the present presets hold there from the warm start, 0.988);
#: scheme 2 from 1.057 to 1.014, still unstable, in 15.5 s instead of 7.7, so it has none
QUICK_ZERO_FALLBACK = {1: True, 2: False}


#: BLAS's thread count is a setting of the whole process: designs that change it run one
#: at a time (a lock, not state: nothing is kept in it)
_BLAS_SETTING = threading.RLock()


def _one_blas_thread_here() -> None:
    """In a design thread: BLAS limited to one thread there too (an OpenMP-based BLAS
    keeps the limit per thread; threadpoolctl, when installed)."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        return
    threadpool_limits(limits=1, user_api="blas")


def one_blas_thread(fn):
    """Run ``fn`` with BLAS limited to one thread (threadpoolctl, when installed): the
    design's matrices are small, and on a loaded machine BLAS threads waiting on each
    other made a quick design 1.5 times slower (benchmarks/design_threads.py).  Designs
    from several threads run one after the other, and the host's setting is back when
    the outermost returns."""
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            from threadpoolctl import threadpool_limits
        except ImportError:                     # optional: as configured then
            return fn(*args, **kwargs)
        with _BLAS_SETTING, threadpool_limits(limits=1, user_api="blas"):
            return fn(*args, **kwargs)
    return wrapper


#: the environment variable that sets :func:`design_threads`
DESIGN_THREADS_ENV = "FLEXARM_DESIGN_THREADS"


def cpu_quota(root: str = "/sys/fs/cgroup") -> float | None:
    """The CPU time this process's cgroup may use, in cores (a container's CPU limit:
    cgroup v2 ``cpu.max``, or v1 ``cpu/cpu.cfs_quota_us`` over ``cpu.cfs_period_us``,
    of the root cgroup as mounted in the container); None without a limit or where
    neither can be read."""
    def words(*path):
        return Path(root, *path).read_text().split()

    for read in (lambda: words("cpu.max")[:2],                                    # v2
                 lambda: words("cpu", "cpu.cfs_quota_us")[:1]
                 + words("cpu", "cpu.cfs_period_us")[:1]):                       # v1
        try:
            q, p = read()
        except (OSError, ValueError):          # not there, or not two words
            continue
        try:
            cores = int(q) / int(p)            # "max" / -1: no limit
        except (ValueError, ZeroDivisionError):
            return None
        return cores if cores > 0 else None
    return None


def design_threads() -> int:
    """Threads of a quick design's objective: the cores this process may use (its CPU
    affinity, and a container's CPU limit, :func:`cpu_quota`), at most 4 (numpy's eig
    releases the GIL: on the idle 2-core machine a design was 1.2-1.5 times faster than
    on one thread, on a loaded one no faster; ``benchmarks/design_speed.py --parts``).
    ``$FLEXARM_DESIGN_THREADS`` (1-64) sets it instead, e.g. 1 for a host that wants no
    threads of an FMU's (the sweep's own local dask workers, one per core, get 1);
    another value is a ValueError naming it."""
    env = os.environ.get(DESIGN_THREADS_ENV, "").strip()
    if env:
        n = int(env) if env.isdigit() else 0
        if not 1 <= n <= 64:
            raise ValueError(f"{DESIGN_THREADS_ENV} = {env!r}: expected a whole number of "
                             "threads from 1 to 64")
        return n
    try:
        n = len(os.sched_getaffinity(0))
    except AttributeError:                      # not on Linux
        n = os.cpu_count() or 1
    quota = cpu_quota()
    if quota is not None:
        n = min(n, math.ceil(quota))
    return max(1, min(n, 4))


def spectral_radius(mats: Sequence[LoopMatrices], K1, K2) -> np.ndarray:
    """Spectral radius of the sampled loop with gains K1, K2 (2, m) at each equilibrium
    (``mats``: (len,); batched per size, the same values as one matrix at a time)."""
    K = np.hstack([np.asarray(K1, float), np.asarray(K2, float)])
    rho = np.empty(len(mats))
    for n in {M.A0.shape[0] for M in mats}:
        ix = [j for j, M in enumerate(mats) if M.A0.shape[0] == n]
        A = np.array([mats[j].A0 + mats[j].B_u @ K @ mats[j].C for j in ix])
        rho[ix] = np.abs(np.linalg.eigvals(A)).max(axis=1)
    return rho


#: rank decisions of :func:`_reachable`: singular values below this (relative) end a step
_REDUCE_TOL = 1e-10
#: :func:`acting_part` keeps a reduction only when it reproduces every eigenvalue
#: modulus of the whole loop to this (relative to the largest, at least 1) at K = 0, at
#: the check gains and at one fixed K of random entries: a part the gains act on, left
#: out, moves its eigenvalues far more; the fixed poles, a cluster computed in another
#: basis, are within 1e-8
_REDUCE_CHECK = 1e-7


def _reachable(A, B, tol=None):
    """Orthonormal basis (N, r) of the reachable subspace of (A (N, N), B (N, k)): the
    smallest A-invariant subspace that contains range(B), by block Krylov steps from B's
    columns scaled to unit length, each step orthogonalized twice against the basis so
    far and its rank decided by singular values above ``tol`` (default
    :data:`_REDUCE_TOL`), times |A| after the first (the columns A U have norm at most
    |A|): the decisions do not depend on the scale of B."""
    tol = _REDUCE_TOL if tol is None else tol
    norms = np.linalg.norm(B, axis=0)
    Q, new, cut = np.zeros((A.shape[0], 0)), B[:, norms > 0] / norms[norms > 0], tol
    while new.shape[1] and Q.shape[1] < A.shape[0]:
        for _ in range(2):
            new = new - Q @ (Q.T @ new)
        U, s, _ = np.linalg.svd(new, full_matrices=False)
        U = U[:, s > cut]
        if not U.shape[1]:
            break
        Q, new, cut = np.hstack([Q, U]), A @ U, tol * max(np.linalg.norm(A, 2), 1e-300)
    return Q


class ActingPart(NamedTuple):
    """The part of a loop the fast gains act on (:func:`acting_part`): A0 (r, r),
    B_u (r, 2), C (2m, r) in its own basis, and the moduli of the loop's other
    eigenvalues, which no gains move (fixed (N - r,))."""
    A0: np.ndarray
    B_u: np.ndarray
    C: np.ndarray
    fixed: np.ndarray


def _split(Q):
    """Orthonormal Q (N, r) and a complement P (N, N - r)."""
    full = np.linalg.qr(Q, mode="complete")[0]
    return full[:, :Q.shape[1]], full[:, Q.shape[1]:]


def acting_part(M: LoopMatrices, check=None) -> ActingPart:
    """The controllable and observable part of a loop matrix's A0 + B_u K C (Kalman's
    decomposition with orthogonal bases, after balancing A0 by an exact diagonal
    similarity): A0 + B_u K C leaves the reachable subspace of (A0, B_u) invariant, and
    within it the unobservable subspace of C, whatever K; so the eigenvalues of the loop
    are those of the part's A0 + B_u K C and, fixed, those of A0 on the rest, and the
    part's eigenvectors give the same derivatives in K.  On this model the rest is the
    poles of the controller's first-order filters, the washout (exp(-T_s/tau_w)) and the
    velocity low-pass (exp(-T_s/tau_v)): 6 of the 20-27 states in scheme 1, 7-8 of 22-29
    in scheme 2 at the presets' tau_w = tau_v = 0.1 s; the objective's
    eigendecompositions then take about 1.5 times less time.  The loop itself (nothing
    fixed) when the reduction does not reproduce the loop's eigenvalue moduli to
    :data:`_REDUCE_CHECK` at K = 0, at the gains ``check`` ((K1, K2), e.g. a design's
    warm start) and at one fixed K."""
    A, B, C = M.A0, M.B_u, M.C
    whole = ActingPart(A, B, C, np.zeros(0))
    from scipy.linalg import matrix_balance            # here: importing flexarm stays light
    Ab, (scale, _) = matrix_balance(A, permute=False, separate=True)   # powers of 2
    Bb, Cb = B / scale[:, None], C * scale[None, :]
    Qc, Pc = _split(_reachable(Ab, Bb))
    A1, B1, C1 = Qc.T @ Ab @ Qc, Qc.T @ Bb, Cb @ Qc
    Qo, Po = _split(_reachable(A1.T, C1.T))
    fixed = np.abs(np.concatenate([np.linalg.eigvals(Pc.T @ Ab @ Pc),
                                   np.linalg.eigvals(Po.T @ A1 @ Po)]))
    part = ActingPart(Qo.T @ A1 @ Qo, Qo.T @ B1, C1 @ Qo, fixed)
    if not fixed.size:
        return whole
    rand = np.random.default_rng(0).normal(0.0, 0.3, (B.shape[1], C.shape[0]))
    gains = [np.zeros_like(rand), rand]
    if check is not None and np.shape(np.hstack(check)) == rand.shape:
        gains.append(np.hstack(check))
    for K in gains:
        full = np.sort(np.abs(np.linalg.eigvals(A + B @ K @ C)))
        red = np.sort(np.concatenate([
            np.abs(np.linalg.eigvals(part.A0 + part.B_u @ K @ part.C)), fixed]))
        if np.abs(full - red).max() > _REDUCE_CHECK * max(full[-1], 1.0):
            return whole
    return part


class _Stack(NamedTuple):
    """Loop matrices for batched LAPACK calls: ``groups``, per size N, (index (g,),
    A0 (g, N, N), B_u (g, N, 2), C (g, 2m, N)) (the delayed points have two states
    more; with :func:`acting_part` the sizes of the acting parts); the moduli of the
    eigenvalues no gains move (``fixed`` (nf,)) and their points (``fixed_ix`` (nf,))."""
    groups: tuple
    fixed_ix: np.ndarray
    fixed: np.ndarray


def _stack(mats, reduce: bool = False, chunk: int | None = None) -> _Stack:
    """:class:`_Stack` of ``mats`` (a list of :class:`LoopMatrices` or :class:`ActingPart`,
    or already stacked); ``reduce``: of the loops' :func:`acting_part` (the same
    objective to round-off); ``chunk``: at most that many matrices a group, so that
    threads share the work (:func:`_lse`'s ``pool``; the groups, and so the sums, do
    not depend on the number of threads)."""
    if isinstance(mats, _Stack):
        return mats
    parts = [M if isinstance(M, ActingPart) else acting_part(M) if reduce
             else ActingPart(*M[:3], np.zeros(0)) for M in mats]
    groups = {}
    for j, M in enumerate(parts):
        groups.setdefault(M.A0.shape[0], []).append(j)
    size = chunk or len(parts)
    chunks = [ix[i:i + size] for ix in groups.values() for i in range(0, len(ix), size)]
    return _Stack(tuple((np.array(ix), np.array([parts[j].A0 for j in ix]),
                         np.array([parts[j].B_u for j in ix]),
                         np.array([parts[j].C for j in ix])) for ix in chunks),
                  np.concatenate([np.full(M.fixed.size, j) for j, M in enumerate(parts)]
                                 + [np.zeros(0, int)]).astype(int),
                  np.concatenate([M.fixed for M in parts] + [np.zeros(0)]))


def _lse_each(K, Kv, mats, beta, mu, m, lead):
    """:func:`_lse` one loop matrix at a time."""
    eig = []
    for M in mats:
        w, V = np.linalg.eig(M.A0 + M.B_u @ K @ M.C)
        W = np.linalg.inv(V)
        eig.append((w, W @ M.B_u, M.C @ V))        # d lambda_i / dK = WB[i] (x) CV[:, i]
    mods = [np.maximum(np.abs(w), 1e-300) for w, _, _ in eig]
    top = max(a.max() + c for a, c in zip(mods, lead))
    total, g = 0.0, np.zeros((2, 2 * m))
    for (w, WB, CV), a, c in zip(eig, mods, lead):
        e = np.exp(beta * (a + c - top))
        total += e.sum()
        coef = e * np.conj(w) / a
        g += np.real((WB.T * coef) @ CV.T)
    return top + np.log(total) / beta + mu * Kv @ Kv, g.ravel() / total + 2 * mu * Kv


def _eig_group(group, K):
    """Eigenvalues w (g, N) of one :class:`_Stack` group's loops with gains K, and
    WB (g, N, 2), CV (g, 2m, N): d lambda_i / dK = WB[i] (x) CV[:, i]."""
    ix, A0, B, C = group
    w, V = np.linalg.eig(A0 + B @ K @ C)
    WB = np.linalg.solve(V, B.astype(complex))   # rows: left eigenvectors times B
    return w, WB, C @ V


def _lse(Kv, mats, beta, mu, m, lead, pool=None):
    """Smooth maximum (log-sum-exp, sharpness beta) of |lambda| + lead[j] over every
    eigenvalue of every loop matrix j, plus mu |K|^2, and its gradient in K (flattened
    2 x 2m).  ``mats``: their :func:`_stack` (batched; the eigenvalues in its ``fixed``
    count in the maximum with no gradient), or a list of
    :class:`LoopMatrices` (one matrix at a time: :data:`QUICK_BEFORE`).  ``pool``: an
    optional executor whose threads take the stack's groups (LAPACK releases the GIL;
    the same result as without)."""
    K = Kv.reshape(2, 2 * m)
    lead = np.asarray(lead, float)
    if not isinstance(mats, _Stack):
        return _lse_each(K, Kv, mats, beta, mu, m, lead)
    parts = []
    each = functools.partial(_eig_group, K=K)
    for (ix, *_), (w, WB, CV) in zip(mats.groups, (pool.map if pool else map)(each,
                                                                             mats.groups)):
        mod = np.maximum(np.abs(w), 1e-300)
        parts.append((w, mod, mod + lead[ix][:, None], WB, CV))
    fixed = mats.fixed + lead[mats.fixed_ix]          # eigenvalues no gain moves
    top = max(max(p[2].max() for p in parts), fixed.max(initial=-np.inf))
    total, g = np.exp(beta * (fixed - top)).sum(), np.zeros((2, 2 * m))
    for w, mod, a, WB, CV in parts:          # d lambda_i / dK = WB[i] (x) CV[:, i]
        e = np.exp(beta * (a - top))
        total += e.sum()
        coef = e * np.conj(w) / mod                  # weight of d|lambda_i| = Re(...)
        g += np.real(np.einsum("gni,gn,gjn->ij", WB, coef, CV))
    return top + np.log(total) / beta + mu * Kv @ Kv, g.ravel() / total + 2 * mu * Kv


def design_structured_gains(mats: Sequence[LoopMatrices], n_starts: int = 8,
                            seed: int = 0, mu: float = 1e-5, K0=None, progress=None,
                            lead=None):
    """Minimize max spectral radius over ``mats`` with u_f = K1 dz_f/dt_f + K2 z_f.

    Parameters
    ----------
    mats : loop matrices at the design equilibria (:func:`loop_matrices`)
    n_starts : random starts besides zero gains (and K0 when given)
    seed : seed of the random starts (the design is deterministic)
    mu : penalty on |K|^2, keeps gains moderate
    K0 : optional (K1, K2) to start from
    progress : optional ``progress(done, total, best_rho)``, called after each start
    lead : optional (len(mats),) offsets added to each point's radius in the objective
        (default 0): max_j (rho_j + lead_j) is minimized, so a point with lead 0.005 is
        held 0.005 below the worst point with lead 0 (:func:`nominal_lead`)

    Returns
    -------
    (K1, K2, rho) : gains (2, m) and the spectral radius at each equilibrium.
    """
    m = mats[0].C.shape[0] // 2
    lead = np.zeros(len(mats)) if lead is None else np.asarray(lead, float)
    rng = np.random.default_rng(seed)
    starts = [np.zeros(4 * m)]
    if K0 is not None:
        starts.append(np.hstack([np.asarray(K0[0], float), np.asarray(K0[1], float)]).ravel())
    starts += [rng.normal(0.0, 0.3, 4 * m) for _ in range(n_starts)]
    best = (np.inf, None)
    stack = _stack(mats)
    for i, K in enumerate(starts, 1):
        for beta in (30.0, 100.0, 300.0, 1000.0, 3000.0):
            K = minimize(_lse, K, args=(stack, beta, mu, m, lead), jac=True,
                         method="L-BFGS-B", options={"maxiter": 3000}).x
        Kr = K.reshape(2, 2 * m)
        r = (spectral_radius(mats, Kr[:, :m], Kr[:, m:]) + lead).max()
        if r < best[0]:
            best = (r, Kr)
        if progress is not None:
            progress(i, len(starts), best[0])
    Kr = best[1]
    return Kr[:, :m].copy(), Kr[:, m:].copy(), spectral_radius(mats, Kr[:, :m], Kr[:, m:])


def nominal_lead(prm: ControllerParams, tags, lead: float) -> np.ndarray:
    """Offsets for :func:`design_structured_gains`' ``lead``: ``lead`` for the design
    points on the plane the controller assumes (k_e_nominal, u_f unscaled, the plant
    modelled), 0 for the others.  The design then holds the task's own environment
    ``lead`` below the worst of the others: the nominal plane gets the damping the
    paper's u_f claim needs, the other planes keep stability."""
    return np.array([lead if (t[0] == prm.k_e_nominal and t[1].gain == 1.0 and len(t) == 2)
                     else 0.0 for t in tags])


@one_blas_thread
def design_for(prm: ControllerParams, arm=None, k_e_set=K_E_SET, gains=None,
               n_starts: int = 8, seed: int = 0, mu: float = 1e-5, K0=None, progress=None,
               unmodelled=(), lead: float = 0.0, extra=(), extra_tags=None):
    """Design structured fast gains for slow gains ``prm`` over :func:`robust_matrices`
    (the task's path in every environment of ``k_e_set``, with the gain margin
    ``gains``), over :func:`unmodelled_matrices` on the planes ``unmodelled``
    (k_e [N/m]; default none), and over the loop matrices ``extra`` (any
    :class:`LoopMatrices` of the same controller, e.g. on plants other than its model,
    benchmarks/robust_presets_design.py; their tags ``extra_tags``, default
    ("extra", index)).  Returns (K1, K2, rho per
    design point, [(k_e, design point)]).  ``progress(message)`` receives one line per
    stage (linearization, each start)."""
    arm = FlexibleArm(ArmParams()) if arm is None else arm
    mats, tags = robust_matrices(arm, prm, k_e_set, gains=gains, progress=progress)
    if unmodelled:
        more, more_tags = unmodelled_matrices(arm, prm, unmodelled)
        mats, tags = mats + more, tags + more_tags
        if progress is not None:
            progress(f"linearized the sampled loop at {len(more)} design points with one "
                     "undamped mode more per link in the plant")
    if len(extra):
        mats = mats + list(extra)
        tags = tags + (list(extra_tags) if extra_tags is not None
                       else [("extra", j) for j in range(len(extra))])
    report = None if progress is None else (
        lambda i, n, r: progress(f"start {i}/{n}: best worst-case spectral radius {r:.5f}"
                                 + (f" (with the nominal lead {lead:g})" if lead else "")))
    K1, K2, rho = design_structured_gains(mats, n_starts=n_starts, seed=seed, mu=mu, K0=K0,
                                          progress=report,
                                          lead=nominal_lead(prm, tags, lead))
    return K1, K2, rho, tags


class QuickSettings(NamedTuple):
    """How :func:`quick_design` optimizes (part of its cache key,
    :func:`flexarm.design.cache.design_key`): ``method`` of scipy's ``minimize`` on the
    smooth maximum :func:`_lse`, its sharpness ``betas`` in a continuation from the warm
    start, ``iterations`` per stage (BFGS: iterations; L-BFGS-B: evaluations), the
    stages ``fallback_betas`` from zero gains (:data:`QUICK_ZERO_FALLBACK`),
    ``shared``: the linearization computes each equilibrium once for its three delays
    (:func:`robust_matrices`) and the objective is batched over the points (the same
    matrices; the objective to round-off); ``unmodelled_delays``: the last stage also
    holds the task's path on k_e_nominal with one undamped mode more per link in the
    plant, the torque at once and these plant steps late (:func:`unmodelled_matrices`;
    empty: not held), below ``hold``, one sample late below 1 + ``late_allowance``.
    Without it a quick design lost the presets' hold on undamped third modes (issue
    21)."""
    method: str = "BFGS"
    betas: tuple = (100.0, 1000.0, 3000.0)
    iterations: int = 60
    fallback_betas: tuple = (30.0, 300.0, 1000.0)
    shared: bool = True
    unmodelled_delays: tuple = (0, 1, 5)
    #: the unmodelled points one whole sample late may be this much above 1 and above
    #: the others (the presets themselves give 1.0084 there on k_e = 50,
    #: docs/robustness.md)
    late_allowance: float = 0.012
    #: the last stage holds the unmodelled points at once and 1 ms late below this radius
    hold: float = 0.999
    #: with ``shared``, the objective's eigenvalues are taken on each loop's
    #: :func:`acting_part` (the same objective to round-off; its eigendecompositions
    #: about 1.5 times faster)
    reduced: bool = True
    #: with ``shared``, the points are evaluated in groups of at most this many
    #: matrices, which threads share (:func:`quick_design`'s ``threads``; 0: one group
    #: per matrix size)
    chunk: int = 12


#: the quick design's settings: full BFGS (16 gains) reaches the radius of
#: :data:`QUICK_BEFORE` in about a third of its evaluations (benchmarks/design_speed.py)
QUICK = QuickSettings()

#: the quick design until version 2 (L-BFGS-B, 4 stages of 250 evaluations, each
#: delay linearized on its own, one matrix at a time): benchmarks/design_speed.py's
#: "before"
QUICK_BEFORE = QuickSettings("L-BFGS-B", (100.0, 300.0, 1000.0, 3000.0), 250,
                             (30.0, 100.0, 300.0, 1000.0), False, (), reduced=False)


@one_blas_thread
def quick_design(arm, prm: ControllerParams, K0=None, progress=None,
                 k_e_set=K_E_SET, lead: float = 0.0, settings: QuickSettings = QUICK,
                 threads: int | None = None):
    """Fast gains for the controller parameters ``prm`` on ``arm`` in a few seconds:
    the structured design of :func:`design_structured_gains` over the task's design
    points on the :func:`flexarm.design.nominal_plant` and the goal (and, per
    :data:`flexarm.design.QUICK_PATH_START`, the path's start) in each environment of
    ``k_e_set`` (:func:`robust_matrices` with ``quick``), warm-started from ``K0``
    (default: the preset gains of the scheme) with a short continuation (``settings``,
    :class:`QuickSettings`); when that ends
    unstable (worst radius >= 1) and :data:`QUICK_ZERO_FALLBACK` says so for the
    scheme, the continuation is run again from zero gains (the first start of
    :func:`design_structured_gains`) and the better result kept, which doubles the time
    of such a design.
    ``lead``: the design points on k_e_nominal are held that much below the others
    (:func:`nominal_lead`).  ``progress(message)`` receives one line per stage.
    The last stage also holds the undamped unmodelled modes
    (``settings.unmodelled_delays``, :func:`unmodelled_matrices`): over the union of
    both point sets, the others minimized while these are held below
    ``settings.hold`` (at once, 1 ms late) and 1 + ``late_allowance`` (one sample late);
    below those levels they do not act; when that leaves the others unstable (>= 1), the
    last stage is run over the others alone instead.  ``threads``: the objective's
    eigendecompositions run on this many threads (default :func:`design_threads`); the
    gains do not depend on it.  Deterministic.  Returns (K1, K2, rho per
    design point of :func:`robust_matrices`); the start is kept when the optimization
    does not improve on it."""

    n_threads = design_threads() if threads is None else max(1, int(threads))
    mats, tags = robust_matrices(arm, prm, k_e_set, quick=True, progress=progress,
                                 shared=settings.shared)
    m = arm.n_delta
    K0 = DESIGNED_GAINS[prm.scheme] if K0 is None else K0
    K0 = (np.asarray(K0[0], float), np.asarray(K0[1], float))
    if K0[0].shape != (2, m):
        K0 = (np.zeros((2, m)), np.zeros((2, m)))         # another number of modes
    limit = {"maxiter": settings.iterations, "gtol": 1e-9} if settings.method == "BFGS" \
        else {"maxiter": 1000, "maxfun": settings.iterations}
    note = f" (with the nominal lead {lead:g})" if lead else ""

    def acting(mats):            # what the objective evaluates, per point
        return [acting_part(M, K0) for M in mats] if settings.shared and settings.reduced \
            else mats

    def continuation(label, K, betas, mats, offsets, best, parts):
        objective = _stack(parts, chunk=settings.chunk) if settings.shared else mats
        with (ThreadPoolExecutor(n_threads, thread_name_prefix="flexarm-design",
                                 initializer=_one_blas_thread_here)
              if n_threads > 1 and settings.shared else contextlib.nullcontext()) as pool:
            for i, beta in enumerate(betas, 1):
                K = minimize(_lse, K, args=(objective, beta, 1e-5, m, offsets, pool),
                             jac=True, method=settings.method, options=limit).x
                report(label, i, betas, K, mats, offsets, best)

    def report(label, i, betas, K, mats, offsets, best):    # keep the best, say so
        Kr = K.reshape(2, 2 * m)
        r = (spectral_radius(mats, Kr[:, :m], Kr[:, m:]) + offsets).max()
        if r < best[0]:
            best[:] = r, (Kr[:, :m].copy(), Kr[:, m:].copy())
        if progress is not None:
            progress(f"quick design ({label}), stage {i}/{len(betas)}: worst spectral "
                     f"radius {best[0]:.5f}{note}")

    offsets = nominal_lead(prm, tags, lead)
    nsub = substeps(prm.T_s, 1e-3)
    delays = tuple(dict.fromkeys(min(d, nsub) for d in settings.unmodelled_delays))
    first = settings.betas[:-1] if delays else settings.betas
    best = [(spectral_radius(mats, *K0) + offsets).max(), K0]
    parts = acting(mats)
    continuation("warm start", np.hstack(K0).ravel(), first, mats, offsets, best, parts)
    if spectral_radius(mats, *best[1]).max() >= 1.0 and QUICK_ZERO_FALLBACK[prm.scheme]:
        continuation("from zero gains", np.zeros(4 * m), settings.fallback_betas, mats,
                     offsets, best, parts)
    if delays:     # the last stage also holds the undamped unmodelled modes below levels
        more, more_tags = unmodelled_matrices(arm, prm, (prm.k_e_nominal,), delays,
                                              progress=progress)
        late = np.array([t[1].delay == nsub for t in more_tags])
        union = mats + more
        r_nom = (spectral_radius(mats, *best[1]) + offsets).max()
        level = np.where(late, 1.0 + settings.late_allowance, settings.hold)
        off_u = np.concatenate([offsets, -np.maximum(level - r_nom, 0.0)])
        again = [(spectral_radius(union, *best[1]) + off_u).max(), best[1]]
        continuation("holding the undamped modes", np.hstack(best[1]).ravel(),
                     settings.betas[-1:], union, off_u, again, parts + acting(more))
        if (spectral_radius(mats, *again[1]) + offsets).max() < 1.0:
            best = again
        else:        # not at the price of the task's own stability: the others alone
            continuation("the undamped modes not held", np.hstack(best[1]).ravel(),
                         settings.betas[-1:], mats, offsets, best, parts)
        if progress is not None:
            rho_u = spectral_radius(more, *best[1])
            progress(f"quick design: with one undamped mode more per link, worst spectral "
                     f"radius {rho_u[~late].max():.5f}" + (
                         f", one sample late {rho_u[late].max():.5f}" if late.any() else ""))
    K1, K2 = best[1]
    return K1, K2, spectral_radius(mats, K1, K2)
