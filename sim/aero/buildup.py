"""Coefficient build-up (thesis equations 3.5 to 3.10) and body forces and moments.

The six coefficients are summed from table lookups (see docs/architecture.md
for the tables and their sources):

    CL = CL(a,h,M) + dCL_elv(ds,h,M) + dCL_flap(df,h,M) + CLQ q'
    CD = CD(a,h,M) + dCD_elv(a,ds,h,M) + dCD_flap(a,df,h,M)
    CY = CYB(M) b + CY_rud(dr,M) + CYP p'
    Cl = CLB(a,h,M) b + Cl_rud(dr,M) + Cl_elv(dd,h,M) + CLP p' + CLR r'
    CM = CM(a,h,M) + dCM_elv(ds,h,M) + dCM_flap(df,h,M) + CMQ q'
    CN = CNB(a,h,M) b + CN_rud(dr,M) + CN_elv(dd,M) + CNP p' + CNR r'

with ``ds = (dL + dR)/2``, ``dd = dL - dR``, ``p' = p b/2V``, ``q' = q c/2V``,
``r' = r b/2V`` (the non-dimensional rates DATCOM's derivatives multiply, in
degrees because DATCOM's derivatives are per degree). Angles in the tables are
degrees; everything entering and leaving this module is SI and radians.

Forces: the wind-axis force vector ``(-D, Y, -L)`` is rotated to body axes by
the transpose of the body-to-wind matrix (4.1). Moments: Cl and Cn are
stability-axis coefficients in DATCOM, so they are rotated about y by alpha
into body axes; CM is the same in both. Moments are dimensionalised with the
span ``b`` (roll, yaw) and the airframe's ``pitch_moment_length_m`` (pitch:
DATCOM's CBARR = 3.0 m by default, 1.5 m in the thesis' model), then
transferred from DATCOM's moment reference to the c.g.

Increments at zero deflection are zero by definition; DATCOM's symmetric
elevon grid (-15..20 deg) and split-flap grid (1..40 deg) do not contain 0,
so a zero row is inserted when the tables are loaded. The differential-elevon
rolling moment is odd in ``dd`` and DATCOM gives it for ``dd`` = 4..90 deg: it
is looked up at ``|dd|`` on a grid with a zero node and its sign restored.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from sim.aero.interp import axis_weights, contract2, contract3, contract4s
from sim.perturb import FA_CM_ALPHA, N_AERO_FACTORS
from src_common.config import Airframe
from src_common.jit import njit

DEG = np.pi / 180.0
RAD2DEG = 180.0 / np.pi

# clamp-mask bits, one per physical input (reported to the flight software)
CLAMP_ALPHA = 1
CLAMP_ALT = 2
CLAMP_MACH = 4
CLAMP_ELEVON_SYM = 8
CLAMP_ELEVON_DIFF = 16
CLAMP_RUDDER = 32
CLAMP_FLAP = 64
CLAMP_BETA = 128  # not a table axis: beta enters linearly; set beyond |beta| > 20 deg
CLAMP_NAMES = ("alpha", "altitude", "mach", "elevon_sym", "elevon_diff", "rudder", "flap", "beta")

COEFF_NAMES = ("CD", "CY", "CL", "Cl", "CM", "CN")
COMPONENT_NAMES = {
    "CD": ("alpha", "elevon", "flap"),
    "CY": ("beta", "rudder", "p"),
    "CL": ("alpha", "elevon", "flap", "q"),
    "Cl": ("beta", "rudder", "elevon", "p", "r"),
    "CM": ("alpha", "elevon", "flap", "q"),
    "CN": ("beta", "rudder", "elevon", "p", "r"),
}

# indices into the fused static+dynamic table (last axis)
_S = {n: i for i, n in enumerate(("CD", "CL", "CM", "CN", "CA", "XCP", "CLA", "CMA",
                                  "CYB", "CNB", "CLB"))}
_D = {n: 11 + i for i, n in enumerate(("CLQ", "CMQ", "CLAD", "CMAD", "CLP", "CYP", "CNP",
                                       "CNR", "CLR"))}
I_CD, I_CL, I_CM, I_CNB, I_CLB = _S["CD"], _S["CL"], _S["CM"], _S["CNB"], _S["CLB"]
I_CLQ, I_CMQ, I_CLP, I_CYP, I_CNP, I_CNR, I_CLR = (
    _D["CLQ"], _D["CMQ"], _D["CLP"], _D["CYP"], _D["CNP"], _D["CNR"], _D["CLR"])

BETA_LIMIT_DEG = 20.0

# geometry vector layout
G_S, G_B, G_C, G_CM, G_ARMX, G_ARMY, G_ARMZ = range(7)


def default_table_path() -> Path:
    return Path(str(resources.files("sim") / "data" / "aero_tables.npz"))


def _with_zero_row(grid: np.ndarray, table: np.ndarray, axis: int) -> tuple[np.ndarray, np.ndarray]:
    """Insert the zero-deflection node (increment 0) into a deflection axis."""
    if np.any(np.isclose(grid, 0.0)):
        return grid, table
    pos = int(np.searchsorted(grid, 0.0))
    g = np.insert(grid, pos, 0.0)
    t = np.insert(table, pos, 0.0, axis=axis)
    return g, t


def _names(z, key: str) -> tuple[str, ...]:
    return tuple(str(s) for s in z[key]) if key in z else ()


@dataclass
class AeroTables:
    """The loaded, augmented tables, as arrays ready for the kernel."""

    tabs: tuple
    meta: dict
    path: str
    #: ``tabs`` packed (:func:`pack_tables`): what the simulator's step is given
    packed: tuple = ()


def load_tables(path: str | Path | None = None) -> AeroTables:
    """Load ``aero_tables.npz`` and arrange it for :func:`aero_fm`."""
    path = Path(path) if path is not None else default_table_path()
    if not path.exists():
        raise FileNotFoundError(
            f"{path}: aerodynamic tables not found; build them with 'python -m sim aero build'"
        )
    with np.load(path, allow_pickle=False) as z:
        d = {k: z[k] for k in z.files}
    f = np.ascontiguousarray
    alpha = f(d["alpha_deg"], dtype=float)
    alt = f(d["alt_m"], dtype=float)
    mach = f(d["mach"], dtype=float)
    sd = f(np.concatenate([d["static"], d["dynamic"]], axis=-1), dtype=float)
    # differential elevon: odd in dd; store |dd| with a zero node
    dgrid, dtab = _with_zero_row(np.asarray(d["diff_defl_deg"], float), d["diff_elevon_cl"], 0)
    diff_tab = f(dtab[..., None], dtype=float)  # (nd, alt, mach, 1)
    sym_alt = f(d["sym_alt_m"], dtype=float)
    sgrid, stab = _with_zero_row(np.asarray(d["sym_defl_deg"], float), d["sym_elevon"], 0)
    _, sdcd = _with_zero_row(np.asarray(d["sym_defl_deg"], float), d["sym_elevon_dcd"], 1)
    sym_cd_alpha = f(d["sym_cd_alpha_deg"], dtype=float)
    flap_alt = f(d["flap_alt_m"], dtype=float)
    fgrid, ftab = _with_zero_row(np.asarray(d["flap_defl_deg"], float), d["flap"], 0)
    _, fdcd = _with_zero_row(np.asarray(d["flap_defl_deg"], float), d["flap_dcd"], 1)
    flap_cd_alpha = f(d["flap_cd_alpha_deg"], dtype=float)
    if "vlm_mach" in d:
        vmach = f(d["vlm_mach"], dtype=float)
        vrud_g = f(d["vlm_rudder_deg"], dtype=float)
        vrud = f(d["vlm_rudder"], dtype=float)
        vdiff_g, vdiff = _with_zero_row(np.asarray(d["vlm_diff_deg"], float), d["vlm_elevon"], 0)
        vbeta = f(d["vlm_beta"], dtype=float)
    else:  # tables built before the vortex-lattice data existed: no lateral control data
        vmach = mach.copy()
        vrud_g = np.array([-25.0, 0.0, 25.0])
        vrud = np.zeros((3, mach.size, 3))
        vdiff_g = np.array([0.0, 90.0])
        vdiff = np.zeros((2, mach.size, 2))
        vbeta = np.zeros((mach.size, 3))
    vdiff_g = f(vdiff_g)
    vdiff = f(vdiff, dtype=float)
    # vlm_beta (mach, 3) as a 2-D table over (mach, dummy) for the 2-D kernel
    vbeta2 = f(np.repeat(vbeta[:, None, :], 2, axis=1))
    dummy = np.array([0.0, 1.0])
    # a grid equal to another is made that array, so that the kernel computes its
    # stencil once (aero_coefficients' _same)
    if np.array_equal(sym_cd_alpha, alpha):
        sym_cd_alpha = alpha
    if np.array_equal(flap_cd_alpha, alpha):
        flap_cd_alpha = alpha
    if np.array_equal(vmach, mach):
        vmach = mach
    idx = np.zeros(_N_STENCIL, dtype=np.int64)
    w = np.zeros(_N_STENCIL)
    buf = np.zeros(64)  # 0-36 the lookups, 40-59 CM(alpha = 0) for a perturbed slope
    arrays = (
        alpha, alt, mach, sd,  # 0-3
        f(dgrid), diff_tab,  # 4-5
        sym_alt, f(sgrid), f(stab, dtype=float), sym_cd_alpha, f(sdcd, dtype=float),  # 6-10
        flap_alt, f(fgrid), f(ftab, dtype=float), flap_cd_alpha, f(fdcd, dtype=float),  # 11-15
        vmach, vrud_g, vrud, vdiff_g, vdiff, dummy, vbeta2,  # 16-22
        idx, w, buf,  # 23-25 scratch
    )
    packed = pack_tables(arrays)
    meta = json.loads(str(d["meta"])) if "meta" in d else {}
    return AeroTables(tabs=tables_view(*packed), meta=meta, path=str(path), packed=packed)


#: dimensions of the kernel's table tuple, entry by entry (23, the int scratch ``idx``)
_TAB_NDIM = (1, 1, 1, 4, 1, 4, 1, 1, 4, 1, 4, 1, 1, 4, 1, 4, 1, 1, 3, 1, 3, 1, 3, 1, 1, 1)
_TAB_IDX = 23
_HDR = 6  # per entry: offset, four dimensions (1 beyond ndim), size


def pack_tables(arrays: tuple) -> tuple[np.ndarray, np.ndarray]:
    """The kernel's table tuple as two arrays: every float entry in one, the layout in the other.

    A compiled call unboxes each array it is given (numba checks its type and
    builds its descriptor): the tuple of 26 costs about 4.6 us a call, two arrays
    a fraction of that. ``floats`` holds the float entries back to back (an
    entry that is the same array as an earlier one, a shared grid, is stored
    once, at the same offset, so that its views are one array again);
    ``ints`` holds ``_HDR`` numbers per entry (offset, the four dimensions,
    the size), then the int scratch. :func:`unpack_tables` (compiled) and
    :func:`tables_view` (Python) rebuild the tuple as views of them.
    """
    offsets: dict[int, int] = {}
    chunks = []
    n = 0
    hdr = np.zeros(_HDR * len(arrays), dtype=np.int64)
    for k, a in enumerate(arrays):
        if a.ndim != _TAB_NDIM[k]:
            raise ValueError(f"aero table entry {k}: {a.ndim} dimensions, expected "
                             f"{_TAB_NDIM[k]}")
        if k == _TAB_IDX:
            off = hdr.size  # the int scratch lives after the layout
        elif id(a) in offsets:
            off = offsets[id(a)]
        else:
            off = offsets[id(a)] = n
            chunks.append(np.ascontiguousarray(a, dtype=float).ravel())
            n += a.size
        shape = tuple(a.shape) + (1,) * (4 - a.ndim)
        hdr[_HDR * k:_HDR * (k + 1)] = (off, *shape, a.size)
    floats = np.concatenate(chunks)
    ints = np.concatenate([hdr, np.zeros(arrays[_TAB_IDX].size, dtype=np.int64)])
    return floats, ints


def tables_view(floats: np.ndarray, ints: np.ndarray) -> tuple:
    """The kernel's table tuple as numpy views of :func:`pack_tables`' arrays."""
    out = []
    for k, nd in enumerate(_TAB_NDIM):
        off, s0, s1, s2, s3, size = (int(v) for v in ints[_HDR * k:_HDR * (k + 1)])
        src = ints if k == _TAB_IDX else floats
        out.append(src[off:off + size].reshape((s0, s1, s2, s3)[:nd]))
    return tuple(out)


@njit
def _t1(f, h, k):
    o = h[_HDR * k]
    return f[o:o + h[_HDR * k + 5]]


@njit
def _t3(f, h, k):
    b = _HDR * k
    return f[h[b]:h[b] + h[b + 5]].reshape((h[b + 1], h[b + 2], h[b + 3]))


@njit
def _t4(f, h, k):
    b = _HDR * k
    return f[h[b]:h[b] + h[b + 5]].reshape((h[b + 1], h[b + 2], h[b + 3], h[b + 4]))


@njit
def unpack_tables(f, h):
    """:func:`tables_view` in compiled code: the table tuple from the two packed arrays."""
    return (_t1(f, h, 0), _t1(f, h, 1), _t1(f, h, 2), _t4(f, h, 3),
            _t1(f, h, 4), _t4(f, h, 5),
            _t1(f, h, 6), _t1(f, h, 7), _t4(f, h, 8), _t1(f, h, 9), _t4(f, h, 10),
            _t1(f, h, 11), _t1(f, h, 12), _t4(f, h, 13), _t1(f, h, 14), _t4(f, h, 15),
            _t1(f, h, 16), _t1(f, h, 17), _t3(f, h, 18), _t1(f, h, 19), _t3(f, h, 20),
            _t1(f, h, 21), _t3(f, h, 22),
            _t1(h, h, _TAB_IDX), _t1(f, h, 24), _t1(f, h, 25))


def geometry_vector(af: Airframe) -> np.ndarray:
    arm = af.moment_arm_body_m
    return np.array([af.ref.area_m2, af.ref.span_m, af.ref.chord_m,
                     af.ref.pitch_moment_length_m, arm[0], arm[1], arm[2]])


# offsets of each axis' stencil in the kernel's idx/w scratch (4 entries each)
(_O_ALPHA, _O_ALT, _O_MACH, _O_SYM_ALT, _O_SYM, _O_SYM_ALPHA, _O_FLAP, _O_FLAP_ALT,
 _O_FLAP_ALPHA, _O_DIFF, _O_VLM_MACH, _O_RUDDER, _O_VLM_DIFF, _O_DUMMY, _O_ALPHA0) = range(
    0, 60, 4)
_N_STENCIL = 64


@njit
def _same(a, b):
    """``a`` and ``b`` are one array (load_tables shares a grid that equals another)."""
    return a.shape[0] == b.shape[0] and a.ctypes.data == b.ctypes.data


@njit
def _stencil_on(grid, base, x, idx, w, o_base, o_own):
    """Offset of the stencil of ``x`` on ``grid``: ``base``'s (at ``o_base``, already
    computed for the same ``x``) when ``grid`` is that array, else computed at ``o_own``."""
    if _same(grid, base):
        return o_base
    axis_weights(grid, x, idx, w, o_own)
    return o_own


@njit
def aero_coefficients(tabs, geom, alpha, beta, vt, mach, alt, surf, p, q, r, comp, coef, fa):
    """Thesis 3.5-3.10: fill ``comp[6, 5]`` (terms) and ``coef[6]`` (sums).

    Rows in ``COEFF_NAMES`` order (CD, CY, CL, Cl, CM, CN), terms in
    ``COMPONENT_NAMES`` order. ``surf`` = [rudder, elevon_left, elevon_right,
    flap] in rad. ``fa`` (``sim.perturb.N_AERO_FACTORS``,) scales the terms:
    ``comp[i, j]`` is multiplied by ``fa[5 i + j]``, and ``CM(alpha)`` becomes
    ``CM(0) + fa[FA_CM_ALPHA] (CM(alpha) - CM(0))`` (one more lookup, made
    only when that factor is not 1). All ones is the nominal model, bit for bit. Returns the
    clamp mask.
    """
    (ga, gh, gm, sd, dgrid, dtab, sh, sg, st, sca, sdcd,
     fh, fg, ft, fca, fdcd, vm, vrg, vr, vdg, vd, dummy, vb, idx, w, buf) = tabs
    a_deg = alpha * 57.29577951308232
    b_deg = beta * 57.29577951308232
    dr = surf[0] * 57.29577951308232
    ds = 0.5 * (surf[1] + surf[2]) * 57.29577951308232
    dd = (surf[1] - surf[2]) * 57.29577951308232
    df = surf[3] * 57.29577951308232
    span = geom[1]
    chord = geom[2]
    v = vt if vt > 1.0 else 1.0
    # non-dimensional rates, in degrees (DATCOM derivatives are per degree)
    pn = p * span / (2.0 * v) * 57.29577951308232
    qn = q * chord / (2.0 * v) * 57.29577951308232
    rn = r * span / (2.0 * v) * 57.29577951308232
    # Each axis' stencil once per evaluation (_O_* offsets into idx/w), shared by
    # every table on that axis; a grid that load_tables found equal to another is
    # the same array, and its stencil is that one's (the same numbers either way)
    ma = axis_weights(ga, a_deg, idx, w, _O_ALPHA)
    mh = axis_weights(gh, alt, idx, w, _O_ALT)
    mm = axis_weights(gm, mach, idx, w, _O_MACH)
    msh = axis_weights(sh, alt, idx, w, _O_SYM_ALT)
    msg = axis_weights(sg, ds, idx, w, _O_SYM)
    o_sca = _stencil_on(sca, ga, a_deg, idx, w, _O_ALPHA, _O_SYM_ALPHA)
    mask = ma | mh * 2 | mm * 4 | msg * 8 | msh * 2
    s = buf[0:20]
    contract3(sd, idx, w, _O_ALPHA, _O_ALT, _O_MACH, s)
    # symmetric elevon increments (defl, alt, mach)
    e = buf[20:24]
    contract3(st, idx, w, _O_SYM, _O_SYM_ALT, _O_MACH, e)
    dcd_e = contract4s(sdcd, idx, w, o_sca, _O_SYM, _O_SYM_ALT, _O_MACH)
    # split flap (held at zero in the jet regime: the zero node gives exactly 0)
    fl0 = 0.0
    fl1 = 0.0
    dcd_f = 0.0
    if df != 0.0:
        mfg = axis_weights(fg, df, idx, w, _O_FLAP)
        mfh = axis_weights(fh, alt, idx, w, _O_FLAP_ALT)
        o_fca = _stencil_on(fca, ga, a_deg, idx, w, _O_ALPHA, _O_FLAP_ALPHA)
        fv = buf[24:28]
        contract3(ft, idx, w, _O_FLAP, _O_FLAP_ALT, _O_MACH, fv)
        mask |= mfg * 64 | mfh * 2
        fl0 = fv[0]
        fl1 = fv[1]
        dcd_f = contract4s(fdcd, idx, w, o_fca, _O_FLAP, _O_FLAP_ALT, _O_MACH)
    # differential elevon rolling moment: odd in dd
    dv = buf[28:29]
    add = dd if dd >= 0.0 else -dd
    mask |= axis_weights(dgrid, add, idx, w, _O_DIFF) * 16
    contract3(dtab, idx, w, _O_DIFF, _O_ALT, _O_MACH, dv)
    cl_diff = dv[0] if dd >= 0.0 else -dv[0]
    # vortex-lattice lateral data
    o_vm = _stencil_on(vm, gm, mach, idx, w, _O_MACH, _O_VLM_MACH)
    rv = buf[29:32]
    mask |= axis_weights(vrg, dr, idx, w, _O_RUDDER) * 32
    contract2(vr, idx, w, _O_RUDDER, o_vm, rv)
    cy_r = rv[0]
    cl_r = rv[1]
    cn_r = rv[2]
    ev = buf[32:34]
    cd_a = s[0]
    cl_a = s[1]
    cm_a = s[2]
    cnb = s[9]
    clb = s[10]
    clq = s[11]
    cmq = s[12]
    clp = s[15]
    cyp = s[16]
    cnp = s[17]
    cnr = s[18]
    clr = s[19]
    dcl_e = e[0]
    dcm_e = e[1]
    mask |= axis_weights(vdg, add, idx, w, _O_VLM_DIFF) * 16
    contract2(vd, idx, w, _O_VLM_DIFF, o_vm, ev)
    cn_e = ev[1] if dd >= 0.0 else -ev[1]
    bv = buf[34:37]
    axis_weights(dummy, 0.0, idx, w, _O_DUMMY)
    contract2(vb, idx, w, o_vm, _O_DUMMY, bv)
    cyb = bv[0]
    bd = b_deg
    if bd > 20.0:
        bd = 20.0
        mask |= 128
    elif bd < -20.0:
        bd = -20.0
        mask |= 128
    if fa[FA_CM_ALPHA] != 1.0:
        # scale the alpha dependence of CM(alpha, h, M) about alpha = 0, keeping CM0
        s0 = buf[40:60]
        axis_weights(ga, 0.0, idx, w, _O_ALPHA0)
        contract3(sd, idx, w, _O_ALPHA0, _O_ALT, _O_MACH, s0)
        cm_a = s0[2] + fa[FA_CM_ALPHA] * (cm_a - s0[2])
    for i in range(6):
        for j in range(5):
            comp[i, j] = 0.0
    comp[0, 0] = cd_a
    comp[0, 1] = dcd_e
    comp[0, 2] = dcd_f
    comp[1, 0] = cyb * bd
    comp[1, 1] = cy_r
    comp[1, 2] = cyp * pn
    comp[2, 0] = cl_a
    comp[2, 1] = dcl_e
    comp[2, 2] = fl0
    comp[2, 3] = clq * qn
    comp[3, 0] = clb * bd
    comp[3, 1] = cl_r
    comp[3, 2] = cl_diff
    comp[3, 3] = clp * pn
    comp[3, 4] = clr * rn
    comp[4, 0] = cm_a
    comp[4, 1] = dcm_e
    comp[4, 2] = fl1
    comp[4, 3] = cmq * qn
    comp[5, 0] = cnb * bd
    comp[5, 1] = cn_r
    comp[5, 2] = cn_e
    comp[5, 3] = cnp * pn
    comp[5, 4] = cnr * rn
    for i in range(6):
        acc = 0.0
        for j in range(5):
            comp[i, j] *= fa[5 * i + j]
            acc += comp[i, j]
        coef[i] = acc
    return mask


@njit
def coefficients_to_body(geom, alpha, beta, qbar, coef, out):
    """Dimensionalise (4.8), rotate wind/stability to body, transfer to the c.g."""
    S = geom[0]
    b = geom[1]
    lm = geom[3]
    qs = qbar * S
    D = qs * coef[0]
    Y = qs * coef[1]
    L = qs * coef[2]
    ca = np.cos(alpha)
    sa = np.sin(alpha)
    cb = np.cos(beta)
    sb = np.sin(beta)
    # F_body = R_bw^T (-D, Y, -L), R_bw the body-to-wind matrix of (4.1)
    fx = -D * ca * cb - Y * ca * sb + L * sa
    fy = -D * sb + Y * cb
    fz = -D * sa * cb - Y * sa * sb - L * ca
    ls = qs * b * coef[3]
    ms = qs * lm * coef[4]
    ns = qs * b * coef[5]
    # stability axes -> body axes (rotation about y by alpha)
    lb = ls * ca - ns * sa
    nb = ls * sa + ns * ca
    # transfer from the moment reference to the c.g.: M_cg = M_ref + r x F
    rx = geom[4]
    ry = geom[5]
    rz = geom[6]
    out[0] = fx
    out[1] = fy
    out[2] = fz
    out[3] = lb + ry * fz - rz * fy
    out[4] = ms + rz * fx - rx * fz
    out[5] = nb + rx * fy - ry * fx


@njit
def aero_fm(tabs, geom, alpha, beta, vt, mach, alt, surf, p, q, r, qbar, out, comp, coef, fa):
    """Body-axis aerodynamic forces and moments about the c.g. into ``out[6]``.

    ``fa``: the term factors of :func:`aero_coefficients` (all ones: nominal).
    Returns the clamp mask (``CLAMP_*`` bits).
    """
    mask = aero_coefficients(tabs, geom, alpha, beta, vt, mach, alt, surf, p, q, r, comp, coef,
                             fa)
    coefficients_to_body(geom, alpha, beta, qbar, coef, out)
    return mask


def clamp_names(mask: int) -> list[str]:
    return [n for i, n in enumerate(CLAMP_NAMES) if mask & (1 << i)]


class AeroModel:
    """The airframe's aerodynamics: tables + geometry, with scratch buffers.

    ``tabs`` and ``geom`` are what the numba kernels take, so a compiled
    equations-of-motion step can call :func:`aero_fm` directly.
    """

    def __init__(self, airframe: Airframe, tables: AeroTables):
        self.airframe = airframe
        self.tables = tables
        self.tabs = tables.tabs
        self.geom = geometry_vector(airframe)
        self._out = np.zeros(6)
        self._comp = np.zeros((6, 5))
        self._coef = np.zeros(6)
        self._surf = np.zeros(4)
        #: term factors passed to the kernels (``sim.perturb``); ones = nominal
        self.fa = np.ones(N_AERO_FACTORS)

    @classmethod
    def load(cls, airframe: Airframe, path: str | Path | None = None) -> AeroModel:
        if path is None and airframe.aero_tables not in ("", "default"):
            path = airframe.aero_tables
        return cls(airframe, load_tables(path))

    def forces_moments(self, alpha, beta, vt, mach, alt, surf, p, q, r, qbar):
        """Body forces and moments about the c.g.: returns ``(out6 copy, mask)``."""
        self._surf[:] = surf
        m = aero_fm(self.tabs, self.geom, float(alpha), float(beta), float(vt), float(mach),
                    float(alt), self._surf, float(p), float(q), float(r), float(qbar),
                    self._out, self._comp, self._coef, self.fa)
        return self._out.copy(), int(m)

    def evaluate(self, alpha, beta, vt, mach, alt, surf, p=0.0, q=0.0, r=0.0, qbar=None) -> dict:
        """Everything about one flight condition, for inspection (not per tick)."""
        if qbar is None:
            raise ValueError("qbar is required")
        out, mask = self.forces_moments(alpha, beta, vt, mach, alt, surf, p, q, r, qbar)
        comp = self._comp.copy()
        coef = self._coef.copy()
        return {
            "coefficients": {n: float(coef[i]) for i, n in enumerate(COEFF_NAMES)},
            "components": {
                n: {c: float(comp[i, j]) for j, c in enumerate(COMPONENT_NAMES[n])}
                for i, n in enumerate(COEFF_NAMES)
            },
            "forces_body_N": {"X": float(out[0]), "Y": float(out[1]), "Z": float(out[2])},
            "moments_body_Nm": {"L": float(out[3]), "M": float(out[4]), "N": float(out[5])},
            "clamped": clamp_names(mask),
        }
