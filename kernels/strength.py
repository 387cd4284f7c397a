"""Strength: hypoelastic Jaumann stress rate, von Mises plasticity, Monaghan artificial stress.

Deviatoric stress rate (Libersky & Petschek 1991; Benz & Asphaug 1994, eq. 2.5), objective
through the Jaumann rate:
    dS/dt = 2 G (eps_dot - tr(eps_dot)/3 I) + S Omega^T + Omega S,
with L = grad v (L_ab = dv_a/dx_b), eps_dot = (L + L^T)/2 and the spin Omega = (L - L^T)/2
(Omega_ab = (dv_a/dx_b - dv_b/dx_a)/2, so for a rigid rotation at rate w about z,
Omega_xy = -w). In 2D this is plane strain: eps_dot_zz = 0 but S_zz evolves.

von Mises plasticity by radial return (Wilkins 1964; Simo & Hughes 1998, Box 3.2): with
J2 = S:S/2 and sigma_vm = sqrt(3 J2), a trial state beyond the yield stress
Y = (Y0 + H eps_p) (1 - e/e_melt) is scaled back onto the surface, S <- S Y/sigma_vm, and the
equivalent plastic strain grows by (sigma_vm - Y)/(3G + H). The thermal softening factor
(Benz & Asphaug 1994) applies when melt_energy > 0. The work of S on the strain rate enters the
internal energy through the momentum/energy pair term, so plastic work heats the material.

Artificial stress (Monaghan 2000, J. Comput. Phys. 159, 290; Gray, Monaghan & Swift 2001,
eqs. 26-29): in the principal frame of sigma, R'_aa = -epsilon sigma'_aa / rho^2 where
sigma'_aa > 0 (tension), 0 otherwise; rotated back, R_i enters the momentum pair term as
f_ij^n (R_i + R_j), f_ij = W(r_ij)/W(dp_ij), dp the reference (initial) particle spacing.
"""

import functools
from types import SimpleNamespace

import warp as wp

from .types import module_name, real_types


@functools.cache
def build(precision: str) -> SimpleNamespace:
    T = real_types(precision)
    Real, vec3, mat33, MaterialParams = T.Real, T.vec3, T.mat33, T.MaterialParams
    M = module_name("strength", precision)

    @wp.func(module=M)
    def jaumann_rate(L: mat33, S: mat33, G: Real) -> mat33:
        """2G dev(eps_dot) + S Omega^T + Omega S  (Pa/s)."""
        eps = Real(0.5) * (L + wp.transpose(L))
        omega = Real(0.5) * (L - wp.transpose(L))
        third = wp.trace(eps) / Real(3.0)
        dev = eps - third * wp.identity(n=3, dtype=Real)
        return Real(2.0) * G * dev + S @ wp.transpose(omega) + omega @ S

    @wp.kernel(module=M)
    def stress_rate(velocity_gradient: wp.array(dtype=mat33), deviatoric_stress: wp.array(dtype=mat33),
                    material_id: wp.array(dtype=wp.int32), materials: wp.array(dtype=MaterialParams),
                    # outputs
                    rate: wp.array(dtype=mat33)):
        """dS/dt of every particle (zero for materials without shear modulus)."""
        i = wp.tid()
        G = materials[material_id[i]].shear_modulus
        if G > Real(0.0):
            rate[i] = jaumann_rate(velocity_gradient[i], deviatoric_stress[i], G)
        else:
            rate[i] = mat33()

    @wp.func(module=M)
    def yield_stress(m: MaterialParams, plastic_strain: Real, e: Real) -> Real:
        y = m.yield_stress + m.hardening_modulus * plastic_strain
        if m.melt_energy > Real(0.0):
            y = y * wp.max(Real(1.0) - e / m.melt_energy, Real(0.0))
        return y

    @wp.func(module=M)
    def von_mises_return(m: MaterialParams, S: mat33, plastic_strain: Real, e: Real) -> tuple[mat33, Real]:
        """(S on or inside the von Mises surface, the plastic strain increment) for the trial S."""
        if m.yield_stress <= Real(0.0) or m.shear_modulus <= Real(0.0):
            if m.melt_energy > Real(0.0) and m.shear_modulus > Real(0.0) and e >= m.melt_energy:
                return mat33(), Real(0.0)
            return S, Real(0.0)
        vm = wp.sqrt(Real(1.5) * wp.ddot(S, S))
        y = yield_stress(m, plastic_strain, e)
        if vm > y:  # vm > y >= 0
            return S * (y / vm), (vm - y) / (Real(3.0) * m.shear_modulus + m.hardening_modulus)
        return S, Real(0.0)

    @wp.kernel(module=M)
    def radial_return(material_id: wp.array(dtype=wp.int32), materials: wp.array(dtype=MaterialParams),
                      internal_energy: wp.array(dtype=Real), accumulate: int,
                      # in-out
                      deviatoric_stress: wp.array(dtype=mat33), plastic_strain: wp.array(dtype=Real)):
        """Scale S back onto the von Mises surface; with ``accumulate`` add the plastic strain."""
        i = wp.tid()
        ep = plastic_strain[i]
        S, dep = von_mises_return(materials[material_id[i]], deviatoric_stress[i], ep, internal_energy[i])
        deviatoric_stress[i] = S
        if accumulate != 0 and dep > Real(0.0):
            plastic_strain[i] = ep + dep

    @wp.func(module=M)
    def tension_bound(a: mat33) -> Real:
        """An upper bound of the eigenvalues of ``a`` (Gershgorin: every one is <= max_k (a_kk +
        sum_l!=k |a_kl|)); <= 0 means no principal value is tensile (most particles of an impact)."""
        g0 = a[0, 0] + wp.abs(a[0, 1]) + wp.abs(a[0, 2])
        g1 = a[1, 1] + wp.abs(a[1, 0]) + wp.abs(a[1, 2])
        g2 = a[2, 2] + wp.abs(a[2, 0]) + wp.abs(a[2, 1])
        return wp.max(g0, wp.max(g1, g2))

    @wp.func(module=M)
    def max_principal(a: mat33) -> Real:
        """The largest eigenvalue of the symmetric part of ``a``, in closed form (Smith 1961,
        Commun. ACM 4, 168: the eigenvalues of a symmetric 3x3 matrix are q + 2 p cos(phi + 2 pi k/3)
        with q = tr(a)/3, p = |a - q I|_F / sqrt(6), cos(3 phi) = det((a - q I)/p)/2, 0 <= phi <= pi/3).
        Evaluated in float64 whatever the precision: the largest root is accurate to about
        1e-15 |a| where it is simple and to about 1e-8 p where it is double (the arccosine's
        slope at -1), several times cheaper than the Jacobi eigensolver (wp.eig3)."""
        a00 = wp.float64(a[0, 0])
        a11 = wp.float64(a[1, 1])
        a22 = wp.float64(a[2, 2])
        a01 = wp.float64(0.5) * (wp.float64(a[0, 1]) + wp.float64(a[1, 0]))
        a02 = wp.float64(0.5) * (wp.float64(a[0, 2]) + wp.float64(a[2, 0]))
        a12 = wp.float64(0.5) * (wp.float64(a[1, 2]) + wp.float64(a[2, 1]))
        q = (a00 + a11 + a22) / wp.float64(3.0)
        b00 = a00 - q
        b11 = a11 - q
        b22 = a22 - q
        off = a01 * a01 + a02 * a02 + a12 * a12
        p2 = b00 * b00 + b11 * b11 + b22 * b22 + wp.float64(2.0) * off
        if p2 <= wp.float64(0.0):
            return Real(q)  # a multiple of the identity
        p = wp.sqrt(p2 / wp.float64(6.0))
        det = b00 * (b11 * b22 - a12 * a12) - a01 * (a01 * b22 - a12 * a02) + a02 * (a01 * a12 - b11 * a02)
        r = wp.clamp(det / (wp.float64(2.0) * p * p * p), wp.float64(-1.0), wp.float64(1.0))
        return Real(q + wp.float64(2.0) * p * wp.cos(wp.acos(r) / wp.float64(3.0)))

    @wp.func(module=M)
    def artificial_stress_of(sig: mat33, rho: Real, epsilon: Real, shear_modulus: Real) -> mat33:
        """R = Q diag(-epsilon max(sigma'_a, 0)/rho^2) Q^T  (m^5/(kg s^2)) of the total stress
        ``sig``; zero for fluids (no shear modulus). Symmetric to the last bit (the mean of the
        product and its transpose), so six values hold it (kernels/momentum_energy.py packs it so)."""
        if shear_modulus <= Real(0.0):
            return mat33()
        if tension_bound(sig) <= Real(0.0):  # no tension: R = 0 without an eigendecomposition
            return mat33()
        Q, d = wp.eig3(sig)  # stress = Q diag(d) Q^T, eigenvectors in the columns of Q
        s = -epsilon / (rho * rho)
        r = vec3(s * wp.max(d[0], Real(0.0)), s * wp.max(d[1], Real(0.0)), s * wp.max(d[2], Real(0.0)))
        m = Q @ wp.diag(r) @ wp.transpose(Q)
        return Real(0.5) * (m + wp.transpose(m))

    @wp.kernel(module=M)
    def artificial_stress(stress: wp.array(dtype=mat33), rho: wp.array(dtype=Real), epsilon: Real,
                          material_id: wp.array(dtype=wp.int32), materials: wp.array(dtype=MaterialParams),
                          # outputs
                          correction: wp.array(dtype=mat33)):
        """R_i of every particle (artificial_stress_of)."""
        i = wp.tid()
        correction[i] = artificial_stress_of(stress[i], rho[i], epsilon, materials[material_id[i]].shear_modulus)

    return SimpleNamespace(stress_rate=stress_rate, radial_return=radial_return,
                           artificial_stress=artificial_stress, jaumann_rate=jaumann_rate,
                           von_mises_return=von_mises_return, artificial_stress_of=artificial_stress_of,
                           tension_bound=tension_bound, max_principal=max_principal)
