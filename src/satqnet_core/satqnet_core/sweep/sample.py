"""Stratified random subsamples of a sweep (``satqnet sweep --sample N --seed S``).

A stratum is a design family of the sweep: the first block that produced a
point and the point's paper families (lattice exponent -1 / 0 / > 0, single
shell or ADS, BPC or MPC; see :mod:`satqnet_core.report.envelopes`). A
sample of N points holds at least one point of every stratum; the other
N - n_strata points are shared among the strata in proportion to their
remaining sizes (largest remainder, ties in stratum order), and drawn
without replacement. The sample depends only on the points (in order), N
and the seed.
"""

import numpy as np

from ..errors import ConfigError

__all__ = ["stratum_of", "strata", "sample_points"]


def _alpha_family(alpha):
    if np.isclose(alpha, -1.0):
        return "alpha -1"
    if np.isclose(alpha, 0.0):
        return "alpha 0"
    return "alpha > 0" if alpha > 0 else f"alpha {alpha:g}"


def stratum_of(point):
    """The stratum of a :class:`~satqnet_core.sweep.SweepPoint`: (block, lattice, shell, service)."""
    cfg = point.cfg
    c, s = cfg["constellation"], cfg["service"]
    shell = "ADS" if float(c.get("polar_fraction") or 0.0) > 0 else "SS"
    service = "BPC" if s["policy"] == "bpc" else "MPC"
    return (point.blocks[0], _alpha_family(float(cfg["ground"]["alpha"])), shell, service)


def strata(points):
    """Stratum -> indices of ``points`` in it, strata sorted."""
    out = {}
    for i, p in enumerate(points):
        out.setdefault(stratum_of(p), []).append(i)
    return dict(sorted(out.items()))


def _quotas(sizes, n):
    """Points per stratum: one each, the rest proportional to size - 1 (largest remainder)."""
    sizes = np.asarray(sizes, dtype=np.int64)
    extra = n - sizes.size
    spare = sizes - 1
    if extra == 0 or spare.sum() == 0:
        return np.ones(sizes.size, np.int64)
    share = extra * spare / spare.sum()
    q = np.floor(share).astype(np.int64)
    left = extra - int(q.sum())
    order = sorted(range(sizes.size), key=lambda i: (-(share[i] - q[i]), i))
    for i in order[:left]:
        q[i] += 1
    return 1 + q


def sample_points(points, n, seed=0):
    """A stratified random subsample of ``points`` (see the module docstring).

    Parameters
    ----------
    points : list of SweepPoint
    n : int
        Sample size; all points when ``n`` >= len(points).
    seed : int

    Returns
    -------
    list of SweepPoint
        In the order of ``points``.

    Raises
    ------
    ConfigError
        When ``n`` is smaller than the number of strata.
    """
    n = int(n)
    if n >= len(points):
        return list(points)
    groups = strata(points)
    if n < len(groups):
        raise ConfigError("--sample", n, f"an integer >= {len(groups)} (one configuration per stratum of the "
                                         "sweep) or >= the sweep's size")
    rng = np.random.default_rng(int(seed))
    keep = []
    for idx, q in zip(groups.values(), _quotas([len(v) for v in groups.values()], n)):
        keep += [idx[i] for i in rng.choice(len(idx), size=int(q), replace=False)]
    return [points[i] for i in sorted(keep)]
