"""Coefficient build-up against the thesis' control matrix (5.13).

At the operating point of (5.12) (5000 m, 140 m/s, alpha = atan(7.5/140)), the
thesis linearised its Simulink model and printed the force and moment per
degree of each control. The DATCOM-derived entries (elevon drag X, lift Z,
rolling moment L, pitching moment M) must be reproduced within 15% by the
``thesis`` airframe (pitching moment dimensionalised with 1.5 m, Figure B.7);
the vortex-lattice entries (rudder Y and N, elevon N) are printed beside the
thesis' values (docs/vlm.md discusses them).
"""

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from sim.aero.buildup import AeroModel
from src_common.atmosphere import isa
from src_common.config import load_airframe

DEG = math.pi / 180
ALT = 5000.0
VT = 140.0
ALPHA = math.atan2(7.5, 140.0)

# (5.13): rows X Y Z L M N; columns rudder, left elevon, right elevon (per degree).
# The text lost the signs; magnitudes only.
THESIS_513 = {
    ("X", "elevon"): 7.4026, ("Z", "elevon"): 141.53, ("L", "elevon"): 71.751,
    ("M", "elevon"): 114.26, ("N", "elevon"): 8.3345,
    ("Y", "rudder"): 166.41, ("N", "rudder"): 178.57,
}
ROWS = "XYZLMN"


@pytest.fixture(scope="module")
def thesis_point():
    af = load_airframe("thesis")
    model = AeroModel.load(af)
    _, _, rho, a = isa(ALT)
    mach = VT / a
    qbar = 0.5 * rho * VT**2

    def fm(surf):
        out, _ = model.forces_moments(ALPHA, 0.0, VT, mach, ALT, surf, 0.0, 0.0, 0.0, qbar)
        return out

    # symmetric elevon that zeroes the pitching moment at this alpha (the trim the
    # thesis linearised about is "very close to an equilibrium point")
    de = brentq(lambda d: fm(np.array([0, d, d, 0.0]))[4], -20 * DEG, 20 * DEG)
    return model, fm, de, mach, qbar


def _per_degree(fm, base, i):
    up = base.copy()
    dn = base.copy()
    up[i] += 0.5 * DEG
    dn[i] -= 0.5 * DEG
    return fm(up) - fm(dn)


def test_trim_elevon_between_the_uncontrolled_responses(thesis_point):
    # 4.3.3: 10 deg of elevon pitches the nose up, 14 deg pitches it down
    _, _, de, _, _ = thesis_point
    assert 10 * DEG < de < 14 * DEG


def test_datcom_entries_of_513(thesis_point):
    # (5.13) is the small-deflection slope: its entries match the DATCOM data about
    # zero deflection (at the 12 deg trim the symmetric-elevon lift curve is already
    # flattening towards DATCOM's 15-20 deg points). X is mostly the elevon lift
    # tilted forward by alpha.
    _, fm, de, mach, qbar = thesis_point
    base = np.zeros(4)
    left = _per_degree(fm, base, 1)
    right = _per_degree(fm, base, 2)
    rud = _per_degree(fm, base, 0)
    lines = [f"thesis airframe, {ALT:.0f} m, {VT:.0f} m/s (Mach {mach:.3f}), qbar {qbar:.0f} Pa,"
             f" trim elevon {de / DEG:.2f} deg"]
    for (row, col), ref in THESIS_513.items():
        i = ROWS.index(row)
        ours = rud[i] if col == "rudder" else left[i]
        lines.append(f"  {row} per deg {col:7s}: ours {ours:+9.3f}   thesis (5.13) {ref:9.3f}")
    print("\n".join(lines))
    # DATCOM-derived entries within 15%, both elevons
    for row in "XZLM":
        i = ROWS.index(row)
        ref = THESIS_513[(row, "elevon")]
        assert abs(left[i]) == pytest.approx(ref, rel=0.15), row
        assert abs(right[i]) == pytest.approx(ref, rel=0.15), row
    # symmetric effects equal, the rolling moment antisymmetric
    assert left[2] == pytest.approx(right[2], rel=1e-6)
    assert left[4] == pytest.approx(right[4], rel=1e-6)
    assert left[3] == pytest.approx(-right[3], rel=1e-6)
    # trailing edge down: more lift (Z more negative), nose down (M negative)
    assert left[2] < 0 and left[4] < 0


def test_default_airframe_pitch_authority_is_twice_the_thesis(thesis_point):
    # the thesis' 1.5 m pitching-moment length halves every CM-derived moment
    _, fm_t, de, mach, qbar = thesis_point
    af = load_airframe("default")
    model = AeroModel.load(af)

    def fm(surf):
        return model.forces_moments(ALPHA, 0.0, VT, mach, ALT, surf, 0.0, 0.0, 0.0, qbar)[0]

    base = np.array([0.0, de, de, 0.0])
    m_def = _per_degree(fm, base, 1)[4]
    m_th = _per_degree(fm_t, base, 1)[4]
    # the moment transfer to the c.g. changes the default slightly; the 2x dominates
    assert m_def / m_th == pytest.approx(2.0, rel=0.1)


def test_rates_enter_through_the_right_reference_lengths(thesis_point):
    model, _, de, mach, qbar = thesis_point
    surf = np.array([0.0, de, de, 0.0])
    r0 = model.evaluate(ALPHA, 0.0, VT, mach, ALT, surf, 0.0, 0.0, 0.0, qbar=qbar)
    r1 = model.evaluate(ALPHA, 0.0, VT, mach, ALT, surf, 0.0, 0.1, 0.0, qbar=qbar)
    # pitch damping: q' = q c / 2V, DATCOM's CMQ is per degree of q'
    dcm = r1["components"]["CM"]["q"] - r0["components"]["CM"]["q"]
    assert dcm < 0  # pitch damping opposes the pitch rate
    assert r1["components"]["CL"]["q"] != 0.0


def test_clamped_axes_reported(thesis_point):
    model, _, _, _, qbar = thesis_point
    r = model.evaluate(30 * DEG, 0.0, 300.0, 0.9, 15000.0, np.zeros(4), qbar=qbar)
    assert {"alpha", "mach", "altitude"} <= set(r["clamped"])
    r = model.evaluate(ALPHA, 0.0, VT, 0.44, ALT, np.zeros(4), qbar=qbar)
    assert r["clamped"] == []


def test_shared_stencils_give_the_lookups_of_each_table_alone():
    """The build-up computes each axis' stencil once and shares it between the tables
    on that axis; each term must still be, to the bit, that table's own lookup."""
    from sim.aero.buildup import load_tables
    from sim.aero.interp import interp_nd

    af = load_airframe("default")
    model = AeroModel.load(af)
    (ga, gh, gm, sd, dgrid, dtab, sh, sg, st, sca, sdcd, fh, fg, ft, *_) = load_tables().tabs
    for a_deg, alt, mach, ds, df, dd in ((3.1, 5000.0, 0.45, -2.3, 5.5, 1.7),
                                          (11.0, 730.0, 0.21, 7.9, 12.0, -4.2),
                                          (-1.0, 9100.0, 0.66, 0.0, 0.0, 0.0)):
        surf = np.array([0.0, (ds + dd / 2) * DEG, (ds - dd / 2) * DEG, df * DEG])
        ev = model.evaluate(a_deg * DEG, 0.0, 150.0, mach, alt, surf, qbar=1e4)
        c = ev["components"]
        # the table inputs in degrees as the kernel forms them from the radians
        r2d = 57.29577951308232
        a_deg = a_deg * DEG * r2d
        ds = 0.5 * (surf[1] + surf[2]) * r2d
        dd = (surf[1] - surf[2]) * r2d
        df = surf[3] * r2d
        s, _ = interp_nd((ga, gh, gm), sd, (a_deg, alt, mach))
        e, _ = interp_nd((sg, sh, gm), st, (ds, alt, mach))
        d, _ = interp_nd((dgrid, gh, gm), dtab, (abs(dd), alt, mach))
        assert c["CM"]["alpha"] == s[2] and c["CD"]["alpha"] == s[0]
        assert c["CL"]["elevon"] == e[0] and c["CM"]["elevon"] == e[1]
        assert c["Cl"]["elevon"] == math.copysign(d[0], dd if dd else 1.0)
        if df:
            f, _ = interp_nd((fg, fh, gm), ft, (df, alt, mach))
            assert c["CL"]["flap"] == f[0] and c["CM"]["flap"] == f[1]


def test_packed_tables_are_the_tables_with_equal_grids_shared():
    from sim.aero.buildup import load_tables, pack_tables, tables_view, unpack_tables

    t = load_tables()
    again = tables_view(*pack_tables(t.tabs))
    for a, b in zip(t.tabs[:23], again[:23], strict=True):
        assert a.shape == b.shape and np.array_equal(a, b)
    # the elevon drag's alpha grid equals the static tables' one: one array, one stencil
    assert np.array_equal(t.tabs[9], t.tabs[0]) and t.tabs[9].ctypes.data == t.tabs[0].ctypes.data
    # the compiled unpacking gives views of the very same memory as the Python tuple
    u = unpack_tables(*t.packed)
    assert [x.ctypes.data for x in u] == [x.ctypes.data for x in t.tabs]
    assert [x.shape for x in u] == [x.shape for x in t.tabs]
