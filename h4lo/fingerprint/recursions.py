"""Compiled (numba) HMM recursions over sparse transitions.

A step's transition matrix has the form ``A_t = self_w[t] I + move_w[t] K_{kernel[t]} + eps[t] J_t``:
a row-stochastic sparse kernel ``K`` (one of a few: adjacency moves or reach classes), a self
weight, and jumps ``J_t`` by the occupancy prior, within the current floor (``group``) or, where a
new sequence starts (``reset``), anywhere (the prior; ``eps`` is 1 there). The kernels are
stacked as one CSR matrix of ``n_kernels * S`` rows (kernel ``k``'s row ``i`` is row ``k S + i``),
with its transpose stacked the same way. Cost per step: the kernel's entries plus ``O(S)``.
"""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def forward_backward_compiled(ll, prior, k_ptr, k_idx, k_val, kt_ptr, kt_idx, kt_val, kernel, self_w, move_w,
                              eps, reset, group, in_floor, n_groups, alpha):
    """Scaled forward-backward: ``alpha (T, S)`` receives the posteriors of the emission
    log-likelihoods ``ll (T, S)``. Returns the total log-likelihood.

    Each step's emissions are exponentiated relative to the best state the prediction reaches
    (not the best state anywhere), so an observation that another floor explains far better
    never underflows the states one can be in: the trace stays on its floor unless the links
    between floors, or a new sequence, take it elsewhere."""
    T, S = ll.shape
    x = np.empty(S)
    g = np.empty(n_groups)
    shift = np.empty(T)
    c = np.empty(T)
    for t in range(T):
        base = kernel[t] * S
        if t == 0 or reset[t]:
            for j in range(S):
                x[j] = prior[j]
        else:
            g[:] = 0.0
            for i in range(S):
                g[group[i]] += alpha[t - 1, i]
            for j in range(S):
                s = 0.0
                for q in range(kt_ptr[base + j], kt_ptr[base + j + 1]):
                    s += kt_val[q] * alpha[t - 1, kt_idx[q]]
                x[j] = self_w[t] * alpha[t - 1, j] + move_w[t] * s + eps[t] * in_floor[j] * g[group[j]]
        m = -np.inf
        for j in range(S):
            if x[j] > 0.0 and ll[t, j] > m:
                m = ll[t, j]
        shift[t] = m
        tot = 0.0
        for j in range(S):
            x[j] *= np.exp(ll[t, j] - m)
            tot += x[j]
        c[t] = tot
        inv = 1.0 / tot
        for j in range(S):
            alpha[t, j] = x[j] * inv
    beta = np.ones(S)
    nb = np.empty(S)
    u = np.empty(S)
    for t in range(T - 1, 0, -1):
        base = kernel[t] * S
        for j in range(S):
            u[j] = np.exp(ll[t, j] - shift[t]) * beta[j]
        pu = 0.0
        g[:] = 0.0
        if reset[t]:
            for j in range(S):
                pu += prior[j] * u[j]
        else:
            for j in range(S):
                g[group[j]] += in_floor[j] * u[j]
        inv = 1.0 / c[t]
        for i in range(S):
            if reset[t]:
                nb[i] = pu * inv
                continue
            s = 0.0
            for q in range(k_ptr[base + i], k_ptr[base + i + 1]):
                s += k_val[q] * u[k_idx[q]]
            nb[i] = (self_w[t] * u[i] + move_w[t] * s + eps[t] * g[group[i]]) * inv
        beta, nb = nb, beta
        s = 0.0
        for j in range(S):
            alpha[t - 1, j] *= beta[j]
            s += alpha[t - 1, j]
        inv = 1.0 / s
        for j in range(S):
            alpha[t - 1, j] *= inv
    logc = 0.0
    for t in range(T):
        logc += np.log(c[t]) + shift[t]
    return logc


@njit(cache=True, nogil=True)
def _best_into(d, j, base, kt_ptr, kt_idx, kt_val, sw, mw, le, reset, log_prior, log_in_floor, gmax, dmax, group):
    """``max_i d[i] + log A[i, j]`` and its ``i`` (the local part exact, the jump by its own max)."""
    best, arg = -np.inf, -1
    seen = False
    for q in range(kt_ptr[base + j], kt_ptr[base + j + 1]):
        i = kt_idx[q]
        w = mw * kt_val[q]
        if i == j:
            w += sw
            seen = True
        if w > 0.0 and d[i] + np.log(w) > best:
            best, arg = d[i] + np.log(w), i
    if not seen and sw > 0.0 and d[j] + np.log(sw) > best:
        best, arg = d[j] + np.log(sw), j
    if le > -np.inf:
        if reset:
            v = le + dmax[0] + log_prior[j]
            if v > best:
                best, arg = v, -2
        else:
            v = le + gmax[group[j]] + log_in_floor[j]
            if v > best:
                best, arg = v, -3
    return best, arg


@njit(cache=True, nogil=True)
def viterbi_compiled(ll, log_prior, kt_ptr, kt_idx, kt_val, kernel, self_w, move_w, eps, reset, group,
                     log_in_floor, n_groups):
    """Most likely state path (log domain). Back-pointers are found again from the stored scores."""
    T, S = ll.shape
    delta = np.empty((T, S))
    gmax = np.empty(n_groups)
    garg = np.empty(n_groups, np.int64)
    dmax = np.empty(1)
    for j in range(S):
        delta[0, j] = log_prior[j] + ll[0, j]
    for t in range(1, T):
        d = delta[t - 1]
        gmax[:] = -np.inf
        for i in range(S):
            if d[i] > gmax[group[i]]:
                gmax[group[i]] = d[i]
        dmax[0] = gmax.max()
        le = np.log(eps[t]) if eps[t] > 0.0 else -np.inf
        for j in range(S):
            best, _ = _best_into(d, j, kernel[t] * S, kt_ptr, kt_idx, kt_val, self_w[t], move_w[t], le, reset[t],
                                 log_prior, log_in_floor, gmax, dmax, group)
            delta[t, j] = best + ll[t, j]
    path = np.empty(T, np.int64)
    path[T - 1] = np.argmax(delta[T - 1])
    for t in range(T - 1, 0, -1):
        d = delta[t - 1]
        gmax[:] = -np.inf
        for i in range(S):
            if d[i] > gmax[group[i]]:
                gmax[group[i]] = d[i]
                garg[group[i]] = i
        dmax[0] = gmax.max()
        le = np.log(eps[t]) if eps[t] > 0.0 else -np.inf
        j = path[t]
        _, arg = _best_into(d, j, kernel[t] * S, kt_ptr, kt_idx, kt_val, self_w[t], move_w[t], le, reset[t],
                            log_prior, log_in_floor, gmax, dmax, group)
        if arg == -2:
            arg = np.argmax(d)
        elif arg == -3:
            arg = garg[group[j]]
        path[t - 1] = arg
    return path
