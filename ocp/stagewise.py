"""The NLP of a stage-structured transcription with derivatives taken stage by stage, optionally compiled.

CasADi's automatic NLP derivatives differentiate the MX graph of the mapped stage Function, which cost most of a
solve. Here the derivatives are taken once, symbolically, of ONE stage (SX), evaluated K times (``map``) and
placed into the NLP's sparse Jacobian and Hessian by a fixed permutation of their nonzeros; optionally compiled
to C (``model.compiled``, cached on disk). Compiling costs more than the solves of one slew save (BENCHMARKS.md,
"Solve time against the issue's target"), so ``compiled="auto"`` only uses a library already cached.

Layout (see ``ocp.transcription``): variables ``x = [z_0, w_0, z_1, w_1, ..., z_K]``, constraints
``g = [g_0, ..., g_{K-1}, g_K]``; stage k's Function ``stage(z_k, w_k, z_{k+1}, P) -> (g_k, L_k)`` and the
terminal ``terminal(z_K, P) -> (g_K, L_K, ...)``; objective ``f = sum_k L_k + L_K``.
Requirement checked at build: every stage is LINEAR in z_{k+1} (the continuity rows), so the Hessian of the
Lagrangian has no coupling between stages and its stage blocks do not overlap.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from model.compiled import compiled_functions, compiler, library_path


def _nonzeros(M: ca.SX) -> ca.SX:
    """The structural nonzeros of M as one dense column (CasADi's column-major order)."""
    return ca.vertcat(*M.nonzeros()) if M.nnz() else ca.SX(0, 1)


def _pattern(M: ca.SX) -> tuple[np.ndarray, np.ndarray]:
    r, c = M.sparsity().get_triplet()
    return np.asarray(r, int), np.asarray(c, int)


def _assemble(nrow: int, ncol: int, rows: np.ndarray, cols: np.ndarray, values: ca.MX) -> ca.MX:
    """The sparse (nrow, ncol) MX matrix with ``values[i]`` at (rows[i], cols[i]) (no duplicates)."""
    order = np.lexsort((rows, cols))            # column-major, as CasADi stores nonzeros
    r, c = rows[order], cols[order]
    if r.size and np.any((np.diff(c) == 0) & (np.diff(r) == 0)):
        raise ValueError("stagewise: overlapping nonzeros (a stage is not linear in the next stage's state)")
    colind = np.searchsorted(c, np.arange(ncol + 1))
    sp = ca.Sparsity(nrow, ncol, colind.tolist(), r.tolist())
    return ca.MX(sp, values[order.tolist()])


def stagewise_nlp(stage: ca.Function, terminal: ca.Function, K: int, compiled: bool | str = "auto",
                  flags: tuple[str, ...] = ("-O1",)) -> tuple[dict, dict]:
    """(nlp, functions): the NLP dict (x, p, f, g) for ``ca.nlpsol`` and, per solver ("ipopt", "fatrop"), the
    NLP derivative Functions under the names and signatures that solver's CasADi interface asks for, to be
    passed as the nlpsol option ``cache`` (see the module docstring). ``compiled``: True evaluates the stage
    Functions as compiled C code (the first build per structure compiles, then the library is cached on disk),
    False in CasADi's virtual machine, "auto" compiled when the library is already cached (by an earlier
    ``compiled=True``), else the virtual machine."""
    nz, nw, n_par = stage.size1_in(0), stage.size1_in(1), stage.size1_in(3)
    z, w, zn, P = (ca.SX.sym("z", nz), ca.SX.sym("w", nw), ca.SX.sym("zn", nz), ca.SX.sym("P", n_par))
    g, L = stage(z, w, zn, P)
    ng = g.numel()
    zw = ca.vertcat(z, w)
    lam, sigma = ca.SX.sym("lam", ng), ca.SX.sym("sigma")
    lag = sigma * L + ca.dot(lam, g)
    if ca.depends_on(ca.jacobian(g, zn), ca.vertcat(z, w, zn)) or ca.depends_on(L, zn):
        raise ValueError("stagewise: the stage must be linear in zn and its L must not depend on zn")
    J_zw, J_zn = ca.jacobian(g, zw), ca.jacobian(g, zn)
    H = ca.hessian(lag, zw)[0]
    gK, LK = terminal(z, P)[:2]
    ngK = gK.numel()
    lamK = ca.SX.sym("lamK", ngK)
    lagK = sigma * LK + ca.dot(lamK, gK)
    JK, HK = ca.jacobian(gK, z), ca.hessian(lagK, z)[0]

    # no "cse" option: on a 3-mode stage it took 6 of the build's 7 s and changed neither solve nor compile time
    fns = (ca.Function("stage_val", [z, w, zn, P], [g, L]),
           ca.Function("stage_jac", [z, w, zn, P], [g, _nonzeros(J_zw), _nonzeros(J_zn)]),
           ca.Function("stage_grad", [z, w, zn, P], [L, ca.gradient(L, zw)]),
           ca.Function("stage_lag", [z, w, zn, P, lam, sigma],
                       [g, L, ca.gradient(lag, zw), ca.gradient(lag, zn), ca.gradient(lag, P), _nonzeros(H)]),
           ca.Function("term_val", [z, P], [gK, LK]),
           ca.Function("term_jac", [z, P], [gK, _nonzeros(JK)]),
           ca.Function("term_grad", [z, P], [LK, ca.gradient(LK, z)]),
           ca.Function("term_lag", [z, P, lamK, sigma],
                       [gK, LK, ca.gradient(lagK, z), ca.gradient(lagK, P), _nonzeros(HK)]))
    if compiled == "auto":      # compiling costs more than the solves of one slew save: only use a cached library
        compiled = compiler() is not None and library_path(fns, flags).exists()
    if compiled:
        fns = compiled_functions(fns, flags)
    f_val, f_jac, f_grad, f_lag, t_val, t_jac, t_grad, t_lag = fns

    n_stage = nz + nw
    n_var, n_con = K * n_stage + nz, K * ng + ngK
    X, Pm = ca.MX.sym("x", n_var), ca.MX.sym("p", n_par)
    lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", n_con)
    W = ca.reshape(X[:K * n_stage], n_stage, K)
    Z, Wc, zK = W[:nz, :], W[nz:, :], X[K * n_stage:]
    Zn = ca.horzcat(Z[:, 1:], zK)
    Pk = ca.repmat(Pm, 1, K)
    Lam, lamK_ = ca.reshape(lam_g[:K * ng], ng, K), lam_g[K * ng:]
    k = np.arange(K)[:, None]

    G, Ls = f_val.map(K)(Z, Wc, Zn, Pk)
    GK, LKv = t_val(zK, Pm)
    nlp = {"x": X, "p": Pm, "f": ca.sum2(Ls) + LKv, "g": ca.vertcat(ca.vec(G), GK)}

    # constraint Jacobian: stage k's rows k*ng.., columns k*n_stage.. (z_k, w_k) and (k+1)*n_stage.. (z_{k+1})
    G1, Vzw, Vzn = f_jac.map(K)(Z, Wc, Zn, Pk)
    GK1, VK = t_jac(zK, Pm)
    (rzw, czw), (rzn, czn), (rK, cK) = _pattern(J_zw), _pattern(J_zn), _pattern(JK)
    rows = np.r_[np.hstack([k * ng + rzw, k * ng + rzn]).ravel(), K * ng + rK]
    cols = np.r_[np.hstack([k * n_stage + czw, (k + 1) * n_stage + czn]).ravel(), K * n_stage + cK]
    jac = _assemble(n_con, n_var, rows, cols, ca.vertcat(ca.vec(ca.vertcat(Vzw, Vzn)), VK))
    g1 = ca.vertcat(ca.vec(G1), GK1)
    # the objective's gradient by its own Functions: with the constraint Jacobian's, every gradient evaluation
    # cost a Jacobian (a robust 11-sample slew: 14.7 of Ipopt's 76 s)
    L1, GL = f_grad.map(K)(Z, Wc, Zn, Pk)
    LK1, GLK = t_grad(zK, Pm)
    grad_f = ca.vertcat(ca.vec(GL), GLK)

    # Lagrangian: its gradient in x (z_{k+1} collects stage k's continuity term and stage k+1's own) and p,
    # and its Hessian, block-diagonal over the stages, then the terminal block
    G2, L2, Gzw, Gzn, GP, VH = f_lag.map(K)(Z, Wc, Zn, Pk, Lam, ca.repmat(lam_f, 1, K))
    GK2, LK2, GzK, GPK, VHK = t_lag(zK, Pm, lamK_, lam_f)
    shifted = ca.vertcat(ca.MX.zeros(n_stage, 1), ca.vec(ca.vertcat(Gzn, ca.MX.zeros(nw, K))))[:n_var]
    grad_x = ca.vertcat(ca.vec(Gzw), ca.MX.zeros(nz, 1)) + shifted + ca.vertcat(ca.MX.zeros(K * n_stage, 1), GzK)
    (rH, cH), (rHK, cHK) = _pattern(H), _pattern(HK)
    hrows = np.r_[(k * n_stage + rH).ravel(), K * n_stage + rHK]
    hcols = np.r_[(k * n_stage + cH).ravel(), K * n_stage + cHK]
    hvals = ca.vertcat(ca.vec(VH), VHK)
    upper = np.flatnonzero(hrows <= hcols)
    hess = _assemble(n_var, n_var, hrows, hcols, hvals)
    hess_triu = _assemble(n_var, n_var, hrows[upper], hcols[upper], hvals[upper.tolist()])

    xp, xpl = ([X, Pm], ["x", "p"]), ([X, Pm, lam_f, lam_g], ["x", "p", "lam_f", "lam_g"])
    nlp_grad = ca.Function("nlp_grad", xpl[0], [ca.sum2(L2) + LK2, ca.vertcat(ca.vec(G2), GK2), grad_x,
                                                ca.sum2(GP) + GPK], xpl[1], ["f", "g", "grad_gamma_x", "grad_gamma_p"])
    nlp_jac_g = ca.Function("nlp_jac_g", xp[0], [g1, jac], xp[1], ["g", "jac_g_x"])
    functions = {
        "ipopt": {"nlp_grad": nlp_grad, "nlp_jac_g": nlp_jac_g,
                  "nlp_grad_f": ca.Function("nlp_grad_f", xp[0], [ca.sum2(L1) + LK1, grad_f], xp[1],
                                            ["f", "grad_f_x"]),
                  "nlp_hess_l": ca.Function("nlp_hess_l", xpl[0], [hess_triu], xpl[1], ["triu_hess_gamma_x_x"])},
        "fatrop": {"nlp_grad": nlp_grad, "nlp_jac_g": nlp_jac_g,
                   "nlp_grad_f": ca.Function("nlp_grad_f", xp[0], [grad_f], xp[1], ["grad_f_x"]),
                   "nlp_hess_l": ca.Function("nlp_hess_l", xpl[0], [grad_x, hess], xpl[1],
                                             ["grad_gamma_x", "hess_gamma_x_x"])},
    }
    return nlp, functions
