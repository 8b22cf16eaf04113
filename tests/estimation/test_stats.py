"""Chi-square quantiles against values from tables (scipy.stats, recorded)."""

import pytest

from rwhe_graph.estimation.stats import chi2_cdf, chi2_isf, chi2_quantile, chi2_sf

# (p, dof, quantile): scipy.stats.chi2.ppf
TABLE = [(0.5, 3, 2.3659738843753377), (0.68, 6, 7.009169946950603),
         (0.95, 6, 12.591587243743977), (0.999, 6, 22.457744484825323),
         (0.95, 96, 119.87093929856714), (0.5, 1, 0.45493642311957283)]


@pytest.mark.parametrize("p, dof, x", TABLE)
def test_quantiles(p, dof, x):
    assert chi2_quantile(p, dof) == pytest.approx(x, rel=1e-9)
    assert chi2_cdf(x, dof) == pytest.approx(p, rel=1e-9)
    assert chi2_sf(x, dof) == pytest.approx(1 - p, rel=1e-7)


def test_far_tail():
    # scipy: chi2.sf(50, 6) = 4.701068998290324e-09, chi2.isf(that, 96) = 197.89181026406374
    assert chi2_sf(50.0, 6) == pytest.approx(4.701068998290324e-09, rel=1e-9)
    assert chi2_isf(4.701068998290324e-09, 96) == pytest.approx(197.89181026406374, rel=1e-9)
