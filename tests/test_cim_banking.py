"""cimloc.cim.banking: which components each bank holds, and the bound on what it leaves out.

Checked against a per-component enumeration written from the definition (a component
belongs to every tile whose box, grown by the overlap and open to infinity on the outer
faces, holds its mean) and against the mixtures themselves evaluated with eq. 10-11.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from cimloc.cim.banking import bank_members, omitted_peak_fraction, truncation_bound
from cimloc.cim.config import CimConfig
from cimloc.cim.mapping import dac_mapping


def _mapping(tiles=(3, 2, 1)):
    cfg = CimConfig().with_overrides({"banking.enabled": True, "banking.tiles": tiles})
    return dac_mapping(np.array([[0.0, 0.0, 0.0], [3.0, 2.0, 1.0]]), cfg)


def _members_by_enumeration(mu, tiles, overlap):
    """For each bank, in the flat order (tx * Ty + ty) * Tz + tz: the components it holds."""
    out = []
    for t in itertools.product(*(range(n) for n in tiles)):
        held = []
        for j, m in enumerate(mu):
            ok = True
            for a in range(3):
                lo = -np.inf if t[a] == 0 else t[a] * 1.0 - overlap[a]  # tiles of 1 m
                hi = np.inf if t[a] == tiles[a] - 1 else (t[a] + 1) * 1.0 + overlap[a]
                ok &= lo <= m[a] <= hi
            if ok:
                held.append(j)
        out.append(held)
    return out


def test_members_match_the_enumeration():
    rng = np.random.default_rng(3)
    mu = rng.uniform([-0.5, -0.5, -0.5], [3.5, 2.5, 1.5], (200, 3))  # some outside the box
    overlap = np.array([0.1, 0.2, 0.0])
    got = bank_members(mu, _mapping(), overlap)
    want = _members_by_enumeration(mu, (3, 2, 1), overlap)
    assert [m.tolist() for m in got] == want
    assert all(m.dtype == np.int64 for m in got)
    # every component is held by at least one bank (the edge tiles reach to infinity)
    assert set(np.concatenate(got).tolist()) == set(range(len(mu)))


def test_one_bank_holds_everything():
    mu = np.random.default_rng(0).uniform(-5, 5, (50, 3))
    (only,) = bank_members(mu, _mapping((1, 1, 1)), 0.0)
    assert only.tolist() == list(range(50))


def test_omitted_peak_fraction_is_eq10_at_the_overlap():
    sigma, alpha, ov = np.array([0.01, 0.02, 0.03]), np.array([0.05, 0.05, 0.1]), np.array([0.1, 0.05, 0.2])
    g = ov**2 / (sigma * (alpha + ov))  # eq. 10's exponent by hand
    assert omitted_peak_fraction(sigma, alpha, ov) == pytest.approx(np.exp(-g).max(), rel=1e-12)
    # per-component widths: the widest component's per axis
    sig2 = np.stack([sigma, 2 * sigma])
    alp2 = np.stack([alpha, alpha])
    g2 = ov**2 / (2 * sigma * (alpha + ov))
    assert omitted_peak_fraction(sig2, alp2, ov) == pytest.approx(np.exp(-g2).max(), rel=1e-12)
    assert omitted_peak_fraction(sigma, alpha, [0.0, 0.1, 0.1]) == 1.0


def _peak_normalized_hmg(x, mu, sigma, alpha):
    """sum of w-less eq. 11 terms 1 / sum_a exp(g_a), (P, M), written out."""
    d = np.abs(x[:, None, :] - mu[None, :, :])
    g = d**2 / (sigma * (alpha + d))
    return 1.0 / np.exp(g).sum(axis=2)


def test_the_bound_holds_for_points_inside_each_tile():
    rng = np.random.default_rng(7)
    mapping = _mapping()
    mu = rng.uniform([0, 0, 0], [3, 2, 1], (120, 3))
    w = rng.dirichlet(np.ones(120))
    sigma, alpha, overlap = np.full(3, 0.02), np.full(3, 0.05), np.full(3, 0.15)
    members = bank_members(mu, mapping, overlap)
    bound = truncation_bound(w, members, sigma, alpha, overlap)
    h = omitted_peak_fraction(sigma, alpha, overlap)
    assert bound == pytest.approx([(w.sum() - w[m].sum()) * h for m in members])
    for b, held in enumerate(members):
        lo = mapping.tile_lo_m(b)
        x = lo + rng.uniform(0, 1, (500, 3)) * mapping.tile_m
        terms = _peak_normalized_hmg(x, mu, sigma, alpha) * w
        omitted = np.delete(terms, held, axis=1).sum(axis=1)  # full mixture minus the bank's
        assert len(held) < len(mu) and np.max(omitted) <= bound[b]
