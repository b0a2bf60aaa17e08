/* C reference of one RK4 step of the simulator's plant: the same maths as sim/dynamics.py
 * (`derivatives`, `step_ws` with method RK4, `_constrain`, `_level`), operation for operation in the
 * same order, so the two agree to the last bits.  It is a yardstick for bench/bench_sim.py, never part
 * of the simulator.
 *
 * The array layouts are not written here: bench/rk4_ref.py compiles this file with one -D flag per
 * index of sim/layout.py (STATE and PARAMS, e.g. -DL_MASS=0 -DL_V1=13 -DL_NX=22) and MAX_ROTORS,
 * POLY_TERMS of sim/airframe.py, so a change to the layout reaches the reference at its next run.
 * Built with -O3 -ffp-contract=off (no fused multiply-add: numba does not contract either).
 */
#include <math.h>

#define GROUND_EPS_M 1e-9
#define KIN_THESIS 1.0

static double battery_voltage(double energy_drawn_j, const double *p)
{
    double frac = energy_drawn_j / p[L_E_CAP];
    if (frac > 1.0)
        frac = 1.0;
    return p[L_V_FULL] - (p[L_V_FULL] - p[L_V_EMPTY]) * frac;
}

static double ground_effect_factor(double z, const double *p)
{
    double R = p[L_GE_RADIUS];
    if (R <= 0.0)
        return 1.0;
    double h = z + p[L_ROTOR_H];
    if (h < 0.5 * R)
        h = 0.5 * R;
    double r = R / (4.0 * h);
    return 1.0 / (1.0 - r * r);
}

static double thrust_scale(const double *x, const double *p)
{
    double n = p[L_BAT_EXP];
    if (n == 0.0)
        return 1.0;
    return pow(battery_voltage(x[L_E], p) / p[L_V_REF], n);
}

static double poly(const double *p, int k, double v, int i)
{
    return (p[k] + v * (p[k + 1] + v * (p[k + 2] + v * p[k + 3]))) * p[L_ROT_GAIN + i];
}

/* body-to-world rotation matrix, row-major R[3 * row + col] (sim/rotation.py) */
static void rotation(const double *x, const double *p, double *R)
{
    if (p[L_KINEMATICS] == KIN_THESIS) {
        double cph = cos(x[L_Q0]), sph = sin(x[L_Q0]);
        double cth = cos(x[L_Q1]), sth = sin(x[L_Q1]);
        double cps = cos(x[L_Q2]), sps = sin(x[L_Q2]);
        R[0] = cth * cps;
        R[3] = cth * sps;
        R[6] = -sth;
        R[1] = sph * sth * cps - cph * sps;
        R[4] = sph * sth * sps + cph * cps;
        R[7] = sph * cth;
        R[2] = cph * sth * cps + sph * sps;
        R[5] = cph * sth * sps - sph * cps;
        R[8] = cph * cth;
    } else {
        double w = x[L_Q0], qx = x[L_Q1], qy = x[L_Q2], qz = x[L_Q3];
        R[0] = 1.0 - 2.0 * (qy * qy + qz * qz);
        R[1] = 2.0 * (qx * qy - w * qz);
        R[2] = 2.0 * (qx * qz + w * qy);
        R[3] = 2.0 * (qx * qy + w * qz);
        R[4] = 1.0 - 2.0 * (qx * qx + qz * qz);
        R[5] = 2.0 * (qy * qz - w * qx);
        R[6] = 2.0 * (qx * qz - w * qy);
        R[7] = 2.0 * (qy * qz + w * qx);
        R[8] = 1.0 - 2.0 * (qx * qx + qy * qy);
    }
}

static void thrust_axis(const double *x, const double *p, double *bx, double *by, double *bz)
{
    if (p[L_KINEMATICS] == KIN_THESIS) {
        double cph = cos(x[L_Q0]), sph = sin(x[L_Q0]);
        double cth = cos(x[L_Q1]), sth = sin(x[L_Q1]);
        double cps = cos(x[L_Q2]), sps = sin(x[L_Q2]);
        *bx = cph * sth * cps + sph * sps;
        *by = cph * sth * sps - sph * cps;
        *bz = cph * cth;
        return;
    }
    double w = x[L_Q0], qx = x[L_Q1], qy = x[L_Q2], qz = x[L_Q3];
    *bx = 2.0 * (qx * qz + w * qy);
    *by = 2.0 * (qy * qz - w * qx);
    *bz = 1.0 - 2.0 * (qx * qx + qy * qy);
}

void rk4_derivatives(const double *x, const double *u, const double *f_ext, const double *p, double *xd)
{
    double s = thrust_scale(x, p);
    double ge = ground_effect_factor(x[L_Z], p);
    double T = 0.0, Lm = 0.0, Mm = 0.0, Nm = 0.0, power = 0.0, fx_arm = 0.0, fy_arm = 0.0;
    int nrot = (int)p[L_NROT];
    for (int i = 0; i < nrot; i++) {
        double ui = u[i];
        if (ui < p[L_PWM_MIN])
            ui = p[L_PWM_MIN];
        else if (ui > p[L_PWM_MAX])
            ui = p[L_PWM_MAX];
        double c = ui - p[L_IDLE];
        if (c < 0.0)
            c = 0.0;
        xd[L_V1 + i] = p[L_ROT_W + i] * (c - x[L_V1 + i]);
        double v = x[L_V1 + i] > 0.0 ? x[L_V1 + i] : 0.0;
        double F = poly(p, L_THRUST_C + POLY_TERMS * i, v, i) * s * ge;
        T += F;
        Lm += p[L_ROT_Y + i] * F;
        Mm -= p[L_ROT_X + i] * F;
        Nm -= p[L_ROT_SPIN + i] * (poly(p, L_TORQUE_C + POLY_TERMS * i, v, i) * s);
        fx_arm += p[L_ROT_X + i] * F;
        fy_arm += p[L_ROT_Y + i] * F;
        power += F * sqrt(F);
    }
    for (int i = nrot; i < MAX_ROTORS; i++)
        xd[L_V1 + i] = 0.0;
    xd[L_E] = p[L_P_IDLE] + p[L_P_COEFF] * power;

    double bx, by, bz;
    thrust_axis(x, p, &bx, &by, &bz);
    double m = p[L_MASS];
    double vx = x[L_VX], vy = x[L_VY], vz = x[L_VZ];
    double ax = (bx * T + f_ext[0] - p[L_DRAG_XY] * vx) / m;
    double ay = (by * T + f_ext[1] - p[L_DRAG_XY] * vy) / m;
    double az = (bz * T + f_ext[2] - p[L_DRAG_Z] * vz) / m - p[L_G];

    Lm -= p[L_CG_DY] * T;
    Mm += p[L_CG_DX] * T;
    double h = p[L_DRAG_H];
    double R[9];
    if (h != 0.0) {
        rotation(x, p, R);
        double fwx = -p[L_DRAG_XY] * vx, fwy = -p[L_DRAG_XY] * vy, fwz = -p[L_DRAG_Z] * vz;
        Lm -= h * (R[1] * fwx + R[4] * fwy + R[7] * fwz);
        Mm += h * (R[0] * fwx + R[3] * fwy + R[6] * fwz);
    }
    double jx = p[L_JXX], jy = p[L_JYY], jz = p[L_JZZ];
    double wp = x[L_P], wq = x[L_Q], wr = x[L_R];
    Lm += (p[L_RATE_DAMP] + p[L_FLAP_DAMP] * T) * wp;
    Mm += (p[L_RATE_DAMP + 1] + p[L_FLAP_DAMP + 1] * T) * wq;
    Nm += (p[L_RATE_DAMP + 2] + p[L_FLAP_DAMP + 2] * T) * wr;
    double k_hub = p[L_HUB_DRAG];
    if (k_hub != 0.0 || p[L_TV_DRAG] != 0.0 || p[L_TV_DRAG + 1] != 0.0 || p[L_TV_DRAG + 2] != 0.0
        || p[L_VEL_DRAG_B] != 0.0 || p[L_VEL_DRAG_B + 1] != 0.0 || p[L_VEL_DRAG_B + 2] != 0.0) {
        double Rb[9];
        rotation(x, p, Rb);
        double vb0 = Rb[0] * vx + Rb[3] * vy + Rb[6] * vz;
        double vb1 = Rb[1] * vx + Rb[4] * vy + Rb[7] * vz;
        double vb2 = Rb[2] * vx + Rb[5] * vy + Rb[8] * vz;
        double fb0 = (p[L_TV_DRAG] * T + p[L_VEL_DRAG_B]) * vb0 - k_hub * (T * vb0 - wr * fy_arm);
        double fb1 = (p[L_TV_DRAG + 1] * T + p[L_VEL_DRAG_B + 1]) * vb1 - k_hub * (T * vb1 + wr * fx_arm);
        double fb2 = (p[L_TV_DRAG + 2] * T + p[L_VEL_DRAG_B + 2]) * vb2;
        ax += (Rb[0] * fb0 + Rb[1] * fb1 + Rb[2] * fb2) / m;
        ay += (Rb[3] * fb0 + Rb[4] * fb1 + Rb[5] * fb2) / m;
        az += (Rb[6] * fb0 + Rb[7] * fb1 + Rb[8] * fb2) / m;
    }
    double pd = Lm / jx + wq * wr * (jy - jz) / jx;
    double qd = Mm / jy + wp * wr * (jz - jx) / jy;
    double rd = Nm / jz + wp * wq * (jx - jy) / jz;

    if (x[L_Z] <= GROUND_EPS_M && vz <= 0.0 && az <= 0.0) {
        ax = ay = az = 0.0;
        pd = qd = rd = 0.0;
    }
    xd[L_X] = vx;
    xd[L_Y] = vy;
    xd[L_Z] = vz;
    xd[L_VX] = ax;
    xd[L_VY] = ay;
    xd[L_VZ] = az;
    xd[L_P] = pd;
    xd[L_Q] = qd;
    xd[L_R] = rd;
    if (p[L_KINEMATICS] == KIN_THESIS) {
        xd[L_Q0] = wp;
        xd[L_Q1] = wq;
        xd[L_Q2] = wr;
        xd[L_Q3] = 0.0;
    } else {
        double qw = x[L_Q0], qx = x[L_Q1], qy = x[L_Q2], qz = x[L_Q3];
        xd[L_Q0] = 0.5 * (-qx * wp - qy * wq - qz * wr);
        xd[L_Q1] = 0.5 * (qw * wp + qy * wr - qz * wq);
        xd[L_Q2] = 0.5 * (qw * wq + qz * wp - qx * wr);
        xd[L_Q3] = 0.5 * (qw * wr + qx * wq - qy * wp);
    }
}

static void level(double *x, const double *p)
{
    if (p[L_KINEMATICS] == KIN_THESIS) {
        x[L_Q0] = 0.0;
        x[L_Q1] = 0.0;
        return;
    }
    double w = x[L_Q0], qx = x[L_Q1], qy = x[L_Q2], qz = x[L_Q3];
    double psi = atan2(2.0 * (w * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz));
    x[L_Q0] = cos(0.5 * psi);
    x[L_Q1] = 0.0;
    x[L_Q2] = 0.0;
    x[L_Q3] = sin(0.5 * psi);
}

static void constrain(double *x, const double *p)
{
    if (p[L_KINEMATICS] != KIN_THESIS) {
        /* numba's x ** 2 on a float is x * x */
        double n = sqrt(x[L_Q0] * x[L_Q0] + x[L_Q1] * x[L_Q1] + x[L_Q2] * x[L_Q2] + x[L_Q3] * x[L_Q3]);
        for (int i = 0; i < 4; i++)
            x[L_Q0 + i] /= n;
    }
    if (x[L_Z] < 0.0) {
        x[L_Z] = 0.0;
        if (x[L_VZ] < 0.0) {
            x[L_VX] = x[L_VY] = x[L_VZ] = 0.0;
            x[L_P] = x[L_Q] = x[L_R] = 0.0;
            level(x, p);
        }
    }
}

/* One RK4 step of x (L_NX) in place, as sim/dynamics.py step_ws(..., RK4, ws). */
void rk4_step(double *x, const double *u, const double *f_ext, const double *p, double dt)
{
    double k1[L_NX], k2[L_NX], k3[L_NX], k4[L_NX], xt[L_NX];
    rk4_derivatives(x, u, f_ext, p, k1);
    for (int i = 0; i < L_NX; i++)
        xt[i] = x[i] + 0.5 * dt * k1[i];
    rk4_derivatives(xt, u, f_ext, p, k2);
    for (int i = 0; i < L_NX; i++)
        xt[i] = x[i] + 0.5 * dt * k2[i];
    rk4_derivatives(xt, u, f_ext, p, k3);
    for (int i = 0; i < L_NX; i++)
        xt[i] = x[i] + dt * k3[i];
    rk4_derivatives(xt, u, f_ext, p, k4);
    for (int i = 0; i < L_NX; i++)
        x[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    constrain(x, p);
}

/* n_steps RK4 steps with the inputs held: the timing loop, inside C. */
void rk4_run(double *x, const double *u, const double *f_ext, const double *p, double dt, long n_steps)
{
    for (long k = 0; k < n_steps; k++)
        rk4_step(x, u, f_ext, p, dt);
}
