"""The NLP of a stage-structured transcription with its derivatives taken block by block, optionally compiled.

CasADi's automatic NLP derivatives differentiate the MX graph of the mapped stage Function, which cost most of a
solve; differentiating a whole stage symbolically instead costs (and compiles) in proportion to the robust samples
it holds. Here a stage is a set of BLOCKS, instances of a few small Functions ``fn(v, q) -> (g, L)`` (one
collocation point of one sample, the path rows at a knot, the stage's linear rows and input penalties). An
instance's v is an affine map of the stage's variables with constant coefficients (a selection, or the collocation
polynomial's derivative) and its q any function of the NLP parameters. The derivatives of ONE instance are taken
symbolically (SX), evaluated for every instance of every stage (``map``) and placed into the NLP's sparse
Jacobian, gradients and Hessian by a constant sparse linear map of their nonzeros: the chain rule through the
affine v, summing the entries that several instances share (the input's). A block's Functions depend neither on
K nor on the other blocks nor on how many samples use them, so one compiled library (``model.compiled``, cached
on disk) serves every NLP of the same model structure.

Layout (see ``ocp.transcription``): variables ``x = [z_0, w_0, z_1, w_1, ..., z_K]``, constraints
``g = [g_0, ..., g_{K-1}, g_K]``; stage k's variables are [z_k, w_k, z_{k+1}] and every row of g_k comes from
exactly one block instance; the terminal ``terminal(z_K, P) -> (g_K, L_K, ...)``; objective ``f`` = the sum of
every instance's L and L_K.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.sparse as sp

from model.compiled import compiled_functions, compiler, library_path

COMPILE_MIN_INSTANCES = 2500
"""``compiled="auto"`` compiles a block whose Function an NLP evaluates at least this many times an iteration
(K x its instances a stage), unless its library is cached already. One collocation point of a 3-mode NL4 arm
compiles in 10-16 s and then evaluates its Hessian ~14x faster than the virtual machine, which repays the compile
after ~76 thousand point Hessians (``scripts/bench_blocks.py``; sooner with the Jacobians it speeds up too): about
one solve of 20-30 iterations, a robust slew's, at this many points (an 11-sample robust slew, K = 90, degree 3, has 2,970). The library then
serves every later NLP of the structure."""


QUICK_FLAGS = ("-O0",)
COMPILE_QUICK_MIN_INSTANCES = 1000
"""``compiled="auto"`` compiles a block of fewer than COMPILE_MIN_INSTANCES instances (whose library is not cached
with the NLP's flags) with QUICK_FLAGS from this many instances on: the default scene's slew at K = 400 (degree 5,
2,000 point instances, 3 modes) solves in 5.8-6.6 s in the virtual machine, 2.6-2.7 s with its point block
compiled at -O0 (2.5 s to compile, once) and 1.6-1.8 s at -O1 (14 s to compile), the same optimum to the bit."""


@dataclass(frozen=True, eq=False)
class Block:
    """``n`` instances a stage of ``fn(v[nv], q[nq]) -> (g[ng_b], L)``: instance i takes ``inputs[:, i]`` (affine
    in the stage's [z; w; zn] with constant coefficients), ``params[:, i]`` (any SX of the parameters P) and puts
    its rows at ``rows[:, i]`` of the stage's g. ``inputs`` (nv, n) and ``params`` (nq, n) SX, ``rows``
    (ng_b, n) int."""

    fn: ca.Function
    inputs: ca.SX
    params: ca.SX
    rows: np.ndarray


@dataclass(frozen=True, eq=False)
class Stage:
    """One stage: SX symbols ``z`` (nz), ``w`` (nw), ``zn`` (nz, the next stage's z) and ``P`` (the NLP
    parameters), ``ng`` rows, each from one instance of one of ``blocks``."""

    z: ca.SX
    w: ca.SX
    zn: ca.SX
    P: ca.SX
    ng: int
    blocks: tuple[Block, ...]


@dataclass(frozen=True, eq=False)
class _Piece:
    """A block laid out over the whole NLP: N instances (all stages), their inputs V = A x + c (A a (nv N, n_var)
    CSR matrix), params Q (nq, N) as an MX of P, and the NLP row of each instance's every row (ng_b, N)."""

    fns: tuple[ca.Function, ...]       # val, jac, grad, lag (possibly compiled)
    A: sp.csr_matrix
    c: np.ndarray
    Q: ca.MX
    q_of_P: ca.MX                       # the distinct params (nq, n) before repetition over the stages
    grow: np.ndarray
    J: tuple[np.ndarray, np.ndarray]    # pattern (rows of g, entries of v) of one instance's Jacobian
    H: tuple[np.ndarray, np.ndarray]    # pattern (entries of v, entries of v) of its Hessian (both triangles)

    @property
    def N(self) -> int:
        return self.grow.shape[1]


def _nonzeros(M: ca.SX) -> ca.SX:
    """The structural nonzeros of M as one dense column (CasADi's column-major order)."""
    return ca.vertcat(*M.nonzeros()) if M.nnz() else ca.SX(0, 1)


def _pattern(M: ca.SX) -> tuple[np.ndarray, np.ndarray]:
    r, c = M.sparsity().get_triplet()
    return np.asarray(r, int), np.asarray(c, int)


def block_functions(fn: ca.Function) -> tuple[tuple[ca.Function, ...], tuple, tuple]:
    """The value, Jacobian, gradient and Lagrangian Functions of one instance of ``fn(v, q) -> (g, L)``, with the
    patterns of its Jacobian and Hessian in v."""
    v, q = ca.SX.sym("v", fn.size1_in(0)), ca.SX.sym("q", fn.size1_in(1))
    g, L = fn(v, q)
    lam, sigma = ca.SX.sym("lam", g.numel()), ca.SX.sym("sigma")
    lag = sigma * L + ca.dot(lam, g)
    J, H = ca.jacobian(g, v), ca.hessian(lag, v)[0]
    name = fn.name()
    # no "cse" option: on a 3-mode stage it took 6 of the build's 7 s and changed neither solve nor compile time
    fns = (ca.Function(f"{name}_val", [v, q], [g, L]),
           ca.Function(f"{name}_jac", [v, q], [g, _nonzeros(J)]),
           ca.Function(f"{name}_grad", [v, q], [L, ca.gradient(L, v)]),
           ca.Function(f"{name}_lag", [v, q, lam, sigma],
                       [g, L, ca.gradient(lag, v), ca.gradient(lag, q), _nonzeros(H)]))
    return fns, _pattern(J), _pattern(H)


def _affine(inputs: ca.SX, variables: ca.SX, name: str) -> tuple[sp.csr_matrix, np.ndarray]:
    """(A, c) with vec(inputs) = A variables + c; an error when the coefficients are not constant."""
    flat = ca.vec(inputs)
    A = ca.jacobian(flat, variables)
    c = ca.substitute(flat, variables, ca.SX.zeros(variables.numel()))
    if not (A.is_constant() and c.is_constant()):
        raise ValueError(f"stagewise: the inputs of block {name} are not affine in the stage's variables with "
                         "constant coefficients")
    A = ca.evalf(A)
    r, col = A.sparsity().get_triplet()
    return (sp.csr_matrix((np.asarray(A.nonzeros()), (r, col)), shape=A.shape),
            np.asarray(ca.evalf(c)).ravel())


def _csr_rows(A: sp.csr_matrix, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every nonzero of the given rows of A: (owner: the position in ``rows``, column, value)."""
    starts = A.indptr[rows]
    counts = A.indptr[rows + 1] - starts
    owner = np.repeat(np.arange(rows.size), counts)
    offsets = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    pos = np.repeat(starts, counts) + offsets
    return owner, A.indices[pos], A.data[pos]


def _dm(A: sp.spmatrix) -> ca.DM:
    """A scipy sparse matrix as a CasADi DM of the same sparsity (duplicates summed)."""
    csc = A.tocsc()
    csc.sum_duplicates()
    return ca.DM(ca.Sparsity(csc.shape[0], csc.shape[1], csc.indptr.tolist(), csc.indices.tolist()), csc.data)


class _Placement:
    """Triplets (row, column, index into a vector of values, coefficient) of a sparse matrix whose nonzeros are a
    constant linear map of that vector; ``matrix`` builds it as an MX."""

    def __init__(self, nrow: int, ncol: int):
        self.nrow, self.ncol = nrow, ncol
        self.parts: list[tuple[np.ndarray, ...]] = []

    def add(self, rows, cols, index, coef) -> None:
        self.parts.append((np.asarray(rows), np.asarray(cols), np.asarray(index), np.asarray(coef, float)))

    def matrix(self, values: ca.MX, keep=None) -> ca.MX:
        """The (nrow, ncol) MX whose entry (r, c) is the sum of coef * values[index] over its triplets (``keep``:
        a filter on (rows, cols), e.g. the upper triangle)."""
        r, c, i, a = (np.concatenate(x) for x in zip(*self.parts))
        if keep is not None:
            mask = keep(r, c)
            r, c, i, a = r[mask], c[mask], i[mask], a[mask]
        key = c.astype(np.int64) * self.nrow + r            # column-major, as CasADi stores nonzeros
        entries, which = np.unique(key, return_inverse=True)
        T = _dm(sp.csc_matrix((a, (which.ravel(), i)), shape=(entries.size, values.numel())))
        cols = entries // self.nrow
        sparsity = ca.Sparsity(self.nrow, self.ncol, np.searchsorted(cols, np.arange(self.ncol + 1)).tolist(),
                               (entries % self.nrow).tolist())
        return ca.MX(sparsity, ca.mtimes(T, values))


def _compile_flags(fns: tuple[ca.Function, ...], instances: int, compiled: bool | str, flags) -> tuple | None:
    """The compiler flags of a block's library (``flags``, or QUICK_FLAGS for "auto" below COMPILE_MIN_INSTANCES),
    or None for the virtual machine."""
    if compiled != "auto":
        return flags if compiled else None
    if compiler() is None:
        return None
    if library_path(fns, flags).exists() or instances >= COMPILE_MIN_INSTANCES:
        return flags
    return QUICK_FLAGS if instances >= COMPILE_QUICK_MIN_INSTANCES else None


def _piece(fn: ca.Function, inputs: ca.SX, variables: ca.SX, params: ca.SX, P: ca.SX, Pm: ca.MX, grow: np.ndarray,
           column_offsets: np.ndarray, n_var: int, compiled: bool | str, flags) -> _Piece:
    """A block (or the terminal) laid out over the NLP: its ``inputs`` (nv, n) in the ``variables`` of one stage,
    repeated at the NLP's columns ``column_offsets`` (one a stage) + the variable's place, ``grow`` the NLP rows
    (ng_b, n x stages)."""
    fns, J, H = block_functions(fn)
    flags = _compile_flags(fns, grow.shape[1], compiled, flags)
    if flags is not None:
        fns = compiled_functions(fns, flags)
    A1, c1 = _affine(inputs, variables, fn.name())
    stages = column_offsets.size
    A1 = A1.tocoo()
    rows = (A1.row[None, :] + A1.shape[0] * np.arange(stages)[:, None]).ravel()
    cols = (A1.col[None, :] + column_offsets[:, None]).ravel()
    A = sp.csr_matrix((np.tile(A1.data, stages), (rows, cols)), shape=(A1.shape[0] * stages, n_var))
    q_of_P = ca.Function("q", [P], [params])(Pm)
    return _Piece(fns, A, np.tile(c1, stages), ca.repmat(q_of_P, 1, stages), q_of_P, grow, J, H)


def _inputs(piece: _Piece, X: ca.MX) -> ca.MX:
    """Every instance's v (nv, N) from the NLP's variables X."""
    return ca.reshape(ca.mtimes(_dm(piece.A), X) + piece.c, piece.A.shape[0] // piece.N, piece.N)


def _place_jacobian(pl: _Placement, piece: _Piece, offset: int) -> None:
    """The Jacobian nonzeros of every instance (values at offset + e + nJ t) through the chain rule."""
    rJ, aJ = piece.J
    nJ, nv, N = rJ.size, piece.A.shape[0] // piece.N, piece.N
    e, t = np.tile(np.arange(nJ), N), np.repeat(np.arange(N), nJ)
    owner, col, coef = _csr_rows(piece.A, aJ[e] + nv * t)
    pl.add(piece.grow[rJ[e], t][owner], col, (offset + e + nJ * t)[owner], coef)


def _place_hessian(pl: _Placement, piece: _Piece, offset: int) -> None:
    """The Hessian nonzeros of every instance (values at offset + e + nH t): A_t' H_t A_t."""
    r1, r2 = piece.H
    nH, nv, N = r1.size, piece.A.shape[0] // piece.N, piece.N
    e, t = np.tile(np.arange(nH), N), np.repeat(np.arange(N), nH)
    o1, c1, d1 = _csr_rows(piece.A, r1[e] + nv * t)
    o2, c2, d2 = _csr_rows(piece.A, (r2[e] + nv * t)[o1])
    pl.add(c1[o2], c2, (offset + e + nH * t)[o1][o2], d1[o2] * d2)


def stagewise_nlp(stage: Stage, terminal: ca.Function, K: int, compiled: bool | str = "auto",
                  flags: tuple[str, ...] = ("-O1",)) -> tuple[dict, dict]:
    """(nlp, functions): the NLP dict (x, p, f, g) for ``ca.nlpsol`` and, per solver ("ipopt", "fatrop"), the
    NLP derivative Functions under the names and signatures that solver's CasADi interface asks for, to be
    passed as the nlpsol option ``cache`` (see the module docstring). ``compiled``: True evaluates every block's
    Functions as compiled C code (the first build per block compiles, then the library is cached on disk), False
    in CasADi's virtual machine, "auto" compiled where the library is cached already or the block has at least
    COMPILE_MIN_INSTANCES instances in the NLP, else compiled with QUICK_FLAGS from COMPILE_QUICK_MIN_INSTANCES on."""
    nz, nw, ng = stage.z.numel(), stage.w.numel(), stage.ng
    n_par = stage.P.numel()
    gK_, LK_ = terminal(stage.z, stage.P)[:2]
    ngK = gK_.numel()
    n_stage = nz + nw
    n_var, n_con = K * n_stage + nz, K * ng + ngK
    X, Pm = ca.MX.sym("x", n_var), ca.MX.sym("p", n_par)
    lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", n_con)
    local = ca.vertcat(stage.z, stage.w, stage.zn)
    stage_cols = np.arange(K) * n_stage
    covered = np.zeros(n_con, int)
    pieces = []
    for b in stage.blocks:
        grow = (b.rows[:, None, :] + ng * np.arange(K)[None, :, None]).reshape(b.rows.shape[0], -1)
        pieces.append(_piece(b.fn, b.inputs, local, b.params, stage.P, Pm, grow, stage_cols, n_var, compiled, flags))
        np.add.at(covered, grow.ravel(), 1)
    term_fn = ca.Function("terminal_block", [stage.z, stage.P], [gK_, LK_])
    pieces.append(_piece(term_fn, stage.z, stage.z, stage.P, stage.P, Pm, K * ng + np.arange(ngK)[:, None],
                         np.array([K * n_stage]), n_var, compiled is True, flags))
    np.add.at(covered, pieces[-1].grow.ravel(), 1)
    if np.any(covered != 1):
        raise ValueError("stagewise: every row of a stage must come from exactly one block instance")

    V = [_inputs(pc, X) for pc in pieces]
    order = np.argsort(np.concatenate([pc.grow.ravel(order="F") for pc in pieces]), kind="stable")

    def rows_of(outputs):                    # the NLP's g from every piece's rows (ng_b, N)
        return ca.vertcat(*[ca.vec(o) for o in outputs])[order.tolist()]

    vals = [pc.fns[0].map(pc.N)(v, pc.Q) for pc, v in zip(pieces, V)]
    nlp = {"x": X, "p": Pm, "f": sum(ca.sum2(L) for _, L in vals), "g": rows_of([g for g, _ in vals])}

    jacs = [pc.fns[1].map(pc.N)(v, pc.Q) for pc, v in zip(pieces, V)]
    pl, offset = _Placement(n_con, n_var), 0
    for pc in pieces:
        _place_jacobian(pl, pc, offset)
        offset += pc.J[0].size * pc.N
    jac = pl.matrix(ca.vertcat(*[ca.vec(VJ) for _, VJ in jacs]))
    g1 = rows_of([g for g, _ in jacs])

    # the objective's gradient by its own Functions: with the constraint Jacobian's, every gradient evaluation
    # cost a Jacobian (a robust 11-sample slew: 14.7 of Ipopt's 76 s)
    grads = [pc.fns[2].map(pc.N)(v, pc.Q) for pc, v in zip(pieces, V)]
    f1 = sum(ca.sum2(L) for L, _ in grads)
    A_T = [_dm(pc.A.T) for pc in pieces]      # the chain rule of a gradient: A' times the instances' gradients
    grad_f = sum(ca.mtimes(At, ca.vec(GL)) for At, (_, GL) in zip(A_T, grads))

    lam_rows = [ca.reshape(lam_g[pc.grow.ravel(order="F").tolist()], pc.grow.shape[0], pc.N) for pc in pieces]
    lags = [pc.fns[3].map(pc.N)(v, pc.Q, lam, ca.repmat(lam_f, 1, pc.N))
            for pc, v, lam in zip(pieces, V, lam_rows)]
    grad_x = sum(ca.mtimes(At, ca.vec(Gv)) for At, (_, _, Gv, _, _) in zip(A_T, lags))
    grad_p = 0
    for pc, (_, _, _, Gq, _) in zip(pieces, lags):          # params repeat over the stages: sum, then chain to P
        n = pc.q_of_P.size2()
        per_param = ca.sum2(ca.reshape(Gq, Gq.size1() * n, pc.N // n))
        grad_p = grad_p + ca.jtimes(ca.vec(pc.q_of_P), Pm, per_param, True)
    hpl, offset = _Placement(n_var, n_var), 0
    for pc in pieces:
        _place_hessian(hpl, pc, offset)
        offset += pc.H[0].size * pc.N
    hvals = ca.vertcat(*[ca.vec(VH) for *_, VH in lags])
    hess = hpl.matrix(hvals)
    hess_triu = hpl.matrix(hvals, keep=lambda r, c: r <= c)

    xp, xpl = ([X, Pm], ["x", "p"]), ([X, Pm, lam_f, lam_g], ["x", "p", "lam_f", "lam_g"])
    nlp_grad = ca.Function("nlp_grad", xpl[0], [sum(ca.sum2(L) for _, L, *_ in lags), rows_of([g for g, *_ in lags]),
                                                grad_x, grad_p], xpl[1], ["f", "g", "grad_gamma_x", "grad_gamma_p"])
    nlp_jac_g = ca.Function("nlp_jac_g", xp[0], [g1, jac], xp[1], ["g", "jac_g_x"])
    functions = {
        "ipopt": {"nlp_grad": nlp_grad, "nlp_jac_g": nlp_jac_g,
                  "nlp_grad_f": ca.Function("nlp_grad_f", xp[0], [f1, grad_f], xp[1], ["f", "grad_f_x"]),
                  "nlp_hess_l": ca.Function("nlp_hess_l", xpl[0], [hess_triu], xpl[1], ["triu_hess_gamma_x_x"])},
        "fatrop": {"nlp_grad": nlp_grad, "nlp_jac_g": nlp_jac_g,
                   "nlp_grad_f": ca.Function("nlp_grad_f", xp[0], [grad_f], xp[1], ["grad_f_x"]),
                   "nlp_hess_l": ca.Function("nlp_hess_l", xpl[0], [grad_x, hess], xpl[1],
                                             ["grad_gamma_x", "hess_gamma_x_x"])},
    }
    return nlp, functions
