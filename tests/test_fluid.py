"""The fluid with entrained air against the two-phase mixture it stands for."""

import pytest

from boomsim.hydraulics.fluid import Fluid, compliance


@pytest.mark.parametrize("n", [1.0, 1.2, 1.4])
@pytest.mark.parametrize("alpha", [0.001, 0.005, 0.02])
def test_the_air_law_is_the_bulk_modulus_of_oil_with_air_bubbles(alpha, n):
    """beta_e = -V dp/dV of oil (beta_l) carrying a volume fraction alpha of free air at tank pressure p_0,
    compressed polytropically, p V_a^n = const: with V_l0 of oil, V_a = alpha V_l0 (p_0 / p)^(1/n), so
    dV/dp = -V_l0 / beta_l - V_a / (n p). The model takes the mixture's volume at p_0 for V (Merritt's
    simplification), which differs by at most alpha; so the two agree to alpha relative."""
    beta_l, p0 = 1e9, 1.0e5
    fl = Fluid(bulk_modulus=beta_l, air_fraction=alpha, air_polytropic_index=n, tank_pressure=p0)
    row = fl.kernel_row()
    for p in (1.5e5, 5e5, 2e6, 1e7):
        v_l0 = 1.0
        v_air = alpha * v_l0 * (p0 / p) ** (1.0 / n)
        beta_mixture = (v_l0 + v_air) / (v_l0 / beta_l + v_air / (n * p))
        assert fl.effective_bulk_modulus(p) == pytest.approx(beta_mixture, rel=1.01 * alpha), p
        assert 1.0 / compliance(row, p)[1] == fl.effective_bulk_modulus(p)
    # with 0.5 % isothermal air the oil is a third as stiff at 5 bar, nearly itself at 50 bar
    fl = Fluid(bulk_modulus=1e9, air_fraction=0.005, tank_pressure=1.0e5)
    assert fl.effective_bulk_modulus(5e5) == pytest.approx(335e6, rel=0.01)
    assert fl.effective_bulk_modulus(5e6) == pytest.approx(990e6, rel=0.01)
