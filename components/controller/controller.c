/* Native C99 twin of the Controller FMU (components/controller/Controller.py over
 * controller_model.py): the backstepping fault-tolerant control law of Zhang et al. 2022,
 * Sec. 3-4, with the five modes ffdsc, fdsc, uncompensated, mb, pd.
 *
 * The Python files are the specification and the test oracle; this file follows them
 * formula by formula and in the same floating-point operation order wherever the Python
 * fixes one (scalar arithmetic, numpy element-wise operations), so that one step of the
 * two agrees to rounding. What numpy leaves to BLAS (the two 256-node dot products
 * S.W, the Frobenius norms) is summed here sequentially per joint; the RBF exponent is
 * computed as controller_model.ControlLaw.activations does, mu2 @ Z + (|Z|^2/eta^2 +
 * |mu|^2/eta^2), the 256 sums mu2 @ Z in the same sequential order over the 8 inputs
 * (shared prefixes: a binary tree of 510 additions instead of 2048).
 *
 * State (plain data, saved and restored by the host with memcpy): the 1032 continuous
 * states in the layout of controller_model.STATE_LAYOUT (v, a2O, Lambda_hat, chi,
 * W 256 x 2 row-major, W_tau 256 x 2), the held PD command, the flags and the constants
 * compiled from the parameters at initialisation.
 *
 * A communication step [t, t + h] (inputs held): n = max(1, ceil(h / h_max - 1e-9))
 * Heun substeps at t + k h / n; p_SD(v) at v(t) and the activations S(Z), S(Z_tau) of
 * the held inputs at b1(t) once per step; mode pd is a sample and hold of the PD torque.
 *
 * Compile with -std=c99 (ISO mode: GCC then does not contract a * b + c into an FMA,
 * which would break the agreement with Python).
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "controller_config.h"
#include "ftc_model.h"

#define NODES 256
#define N_STATE (8 + 4 * NODES)
#define X_V 0
#define X_A2O 2
#define X_LH 4
#define X_CHI 6
#define X_W 8
#define X_WT (8 + 2 * NODES)
#define N_INPUTS 14 /* value references 0..13: q, dq, yd, dyd, ddyd, tau_sd, phi */

enum { MODE_FFDSC = 1, MODE_FDSC = 2, MODE_UNCOMPENSATED = 3, MODE_MB = 4, MODE_PD = 5 };

/* Parts of the state, in the order of STATE_LAYOUT (for messages). */
static const struct {
    const char *name;
    int start, len;
} PARTS[6] = {{"v", X_V, 2},    {"a2O", X_A2O, 2},     {"Lambda_hat", X_LH, 2},
              {"chi", X_CHI, 2}, {"W", X_W, 2 * NODES}, {"W_tau", X_WT, 2 * NODES}};

/* Constants of the control law, compiled from the parameters (ControlLaw.__init__). */
typedef struct {
    int mode, use_W, use_Wt, a2O_from_a2I, paper_eq50;
    double K1[2], K2[2], K3[2], Kp[2], Kd[2];
    double sigma[2], sigma_t[2], Gd[2], dd[2], gchi[2], chi_min[2], chi_max[2], Lbar[2];
    double v0[2], chi0[2], tau_scale[2];
    double c, alpha2, beta2, b_a, b_l, b_inf, qp, leak, sgn_width, barrier_floor;
    double freeze_sat, h_max;
    double gam_W, gam_Wt;        /* -sign_W Gamma, -sign_Wtau Gamma_tau (0 if W_tau off) */
    double mu_m, inv_w2, mu_sq;  /* mu2 entry of centre coordinate +rbf_centre; 1/eta^2;
                                    |mu|^2/eta^2 */
    /* nominal model (plant_model._terms, gravity) */
    double Ma, Mb, Md, G1c, G12c;
    /* nominal actuator (p_SD of eq. 39) */
    double u_M[2], k[2], r[2], zl[2], zr[2];
} Law;

typedef struct {
    double x[N_STATE];
    double v_hold[2];
    double t0, pd_k;  /* Model Exchange, mode pd: the next sample is t0 + pd_k h_max */
    int started, reached, warned;
    Law law;
} ControllerState;

typedef struct {
    double q[2], dq[2], yd[2], dyd[2], ddyd[2], tsd[2], phi[2];
} Inputs;

typedef struct {  /* ControlLaw.stage1 */
    double e1[2], kb[2], a1[2], da1[2], e2[2];
} Stage1;

typedef struct {  /* M, C, G of the held q, dq (mode mb) */
    double M[2][2], C[2][2], G[2];
} Nominal;

static const double LN2 = 0.69314718055994530942;  /* math.log(2.0) */
static const double REACH = 40.0;                  /* actuator_model._REACH */
static const double MAX_SUBSTEPS = 1e9;

/* ------------------------------------------------------------------ parameters */

typedef enum { ANY, POSITIVE, NONNEG, SIGN } Rule;

/* ControllerParams fields in dataclass order (mode and a2O_from_a2I have no rule). */
static const struct {
    const char *name;
    int vr, joint;
    Rule rule;
} FIELDS[] = {
    {"K1", VR_K1_1, 1, POSITIVE},
    {"K2", VR_K2_1, 1, POSITIVE},
    {"K3", VR_K3_1, 1, POSITIVE},
    {"c", VR_c, 0, POSITIVE},
    {"p", VR_ft_p, 0, POSITIVE},
    {"q", VR_ft_q, 0, POSITIVE},
    {"alpha2", VR_alpha2, 0, POSITIVE},
    {"beta2", VR_beta2, 0, NONNEG},
    {"b_a", VR_b_a, 0, NONNEG},
    {"b_l", VR_b_l, 0, NONNEG},
    {"b_inf", VR_b_inf, 0, POSITIVE},
    {"Gamma", VR_Gamma, 0, POSITIVE},
    {"sigma", VR_sigma_1, 1, POSITIVE},
    {"Gamma_tau", VR_Gamma_tau, 0, POSITIVE},
    {"sigma_tau", VR_sigma_tau_1, 1, POSITIVE},
    {"rbf_width", VR_rbf_width, 0, POSITIVE},
    {"rbf_centre", VR_rbf_centre, 0, POSITIVE},
    {"rbf_tau_scale", VR_rbf_tau_scale_1, 1, POSITIVE},
    {"Gamma_d", VR_Gamma_d_1, 1, POSITIVE},
    {"delta_d", VR_delta_d_1, 1, NONNEG},
    {"leak_sign_d", VR_leak_sign_d, 0, SIGN},
    {"sign_W", VR_sign_W, 0, SIGN},
    {"sign_Wtau", VR_sign_Wtau, 0, SIGN},
    {"gamma_chi", VR_gamma_chi_1, 1, NONNEG},
    {"chi0", VR_chi0_1, 1, ANY},
    {"chi_min", VR_chi_min_1, 1, ANY},
    {"chi_max", VR_chi_max_1, 1, ANY},
    {"Kp", VR_Kp_1, 1, POSITIVE},
    {"Kd", VR_Kd_1, 1, POSITIVE},
    {"Lambda_bar", VR_Lambda_bar_1, 1, NONNEG},
    {"sgn_width", VR_sgn_width, 0, NONNEG},
    {"v0", VR_v0_1, 1, ANY},
    {"barrier_floor", VR_barrier_floor, 0, POSITIVE},
    {"freeze_sat", VR_freeze_sat, 0, NONNEG},
};

/* PlantParams fields that must be finite and > 0 (g only finite). */
static const struct {
    const char *name;
    int vr;
} PLANT[] = {{"m1", VR_m1},   {"m2", VR_m2},   {"l1", VR_l1}, {"l2", VR_l2},
             {"lc1", VR_lc1}, {"lc2", VR_lc2}, {"I1", VR_I1}, {"I2", VR_I2}};

/* ActuatorParams fields and rules. */
static const struct {
    const char *name;
    int vr;
    Rule rule;
} ACTUATOR[] = {{"u_M", VR_u_M_1, POSITIVE}, {"k", VR_k_1, POSITIVE}, {"r", VR_r_1, POSITIVE},
                {"zeta_l", VR_zeta_l_1, NONNEG}, {"zeta_r", VR_zeta_r_1, NONNEG}};

/* ControllerParams.problems() */
static void check_controller(const double *v, FtcProblems *pr) {
    char b1[32], b2[32], b3[32], label[40];
    int first = pr->count;
    size_t f;
    int i;
    double mode = v[VR_mode];
    if (!(mode == 1.0 || mode == 2.0 || mode == 3.0 || mode == 4.0 || mode == 5.0)) {
        if (mode == floor(mode) && fabs(mode) < 1e18)
            snprintf(b1, sizeof b1, "%lld", (long long)mode);  /* an int in Python */
        else
            ftc_repr(b1, mode);
        ftc_problem(pr, "parameter mode = %s must be one of ffdsc, fdsc, uncompensated, mb, pd",
                    b1);
    }
    for (f = 0; f < sizeof FIELDS / sizeof FIELDS[0]; f++) {
        int n = FIELDS[f].joint ? 2 : 1;
        for (i = 0; i < n; i++) {
            double x = v[FIELDS[f].vr + i];
            if (FIELDS[f].joint)
                snprintf(label, sizeof label, "%s[%d]", FIELDS[f].name, i + 1);
            else
                snprintf(label, sizeof label, "%s", FIELDS[f].name);
            ftc_repr(b1, x);
            if (!isfinite(x))
                ftc_problem(pr, "parameter %s = %s must be finite", label, b1);
            else if (FIELDS[f].rule == POSITIVE && !(x > 0.0))
                ftc_problem(pr, "parameter %s = %s must be > 0", label, b1);
            else if (FIELDS[f].rule == NONNEG && x < 0.0)
                ftc_problem(pr, "parameter %s = %s must be >= 0", label, b1);
            else if (FIELDS[f].rule == SIGN && x != -1.0 && x != 1.0)
                ftc_problem(pr, "parameter %s = %s must be -1 or +1", label, b1);
        }
    }
    {
        static const char *const pq_name[2] = {"p", "q"};
        const int pq_vr[2] = {VR_ft_p, VR_ft_q};
        for (i = 0; i < 2; i++) {
            double x = v[pq_vr[i]];
            if (isfinite(x) && (x != trunc(x) || fmod(x, 2.0) == 0.0))
                ftc_problem(pr, "parameter %s = %s must be an odd integer (Lemma 2)",
                            pq_name[i], ftc_repr(b1, x));
        }
        if (!(v[VR_ft_q] < v[VR_ft_p]))
            ftc_problem(pr, "parameter q = %s must be < p = %s (Lemma 2)",
                        ftc_repr(b1, v[VR_ft_q]), ftc_repr(b2, v[VR_ft_p]));
    }
    if (pr->count == first) {
        for (i = 0; i < 2; i++) {
            double lo = v[VR_chi_min_1 + i], x = v[VR_chi0_1 + i], hi = v[VR_chi_max_1 + i];
            if (!(lo <= x && x <= hi))
                ftc_problem(pr, "parameter chi0[%d] = %s must lie in [chi_min, chi_max] = "
                            "[%s, %s]", i + 1, ftc_repr(b1, x), ftc_repr(b2, lo),
                            ftc_repr(b3, hi));
        }
    }
    if (v[VR_barrier_floor] >= 1.0)
        ftc_problem(pr, "parameter barrier_floor = %s must be < 1",
                    ftc_repr(b1, v[VR_barrier_floor]));
}

/* PlantParams.check(): every rule it checks (Python raises on the first; first_only
 * stops there too). */
static void check_plant(const double *v, FtcProblems *pr, int first_only) {
    char b1[32];
    size_t f;
    for (f = 0; f < sizeof PLANT / sizeof PLANT[0]; f++) {
        double x = v[PLANT[f].vr];
        if (!(isfinite(x) && x > 0.0)) {
            ftc_problem(pr, "parameter %s = %s must be finite and > 0", PLANT[f].name,
                        ftc_repr(b1, x));
            if (first_only) return;
        }
    }
    if (!isfinite(v[VR_g]))
        ftc_problem(pr, "parameter g = %s must be finite", ftc_repr(b1, v[VR_g]));
}

/* ActuatorParams.problems() */
static void check_actuator(const double *v, FtcProblems *pr) {
    char b1[32];
    size_t f;
    int i;
    for (f = 0; f < sizeof ACTUATOR / sizeof ACTUATOR[0]; f++) {
        for (i = 0; i < 2; i++) {
            double x = v[ACTUATOR[f].vr + i];
            int ok = isfinite(x) && (ACTUATOR[f].rule == POSITIVE ? x > 0.0 : x >= 0.0);
            if (!ok)
                ftc_problem(pr, "parameter %s[%d] = %s must be finite and %s",
                            ACTUATOR[f].name, i + 1, ftc_repr(b1, x),
                            ACTUATOR[f].rule == POSITIVE ? "> 0" : ">= 0");
        }
    }
}

/* Controller._compile */
static void check_h_max(const double *v, FtcProblems *pr) {
    char b1[32];
    if (!(isfinite(v[VR_h_max]) && v[VR_h_max] > 0.0))
        ftc_problem(pr, "parameter h_max = %s must be finite and > 0",
                    ftc_repr(b1, v[VR_h_max]));
}

/* Every rule the parameters break, in the order of the interface table. */
static void check(const double *v, FtcProblems *pr) {
    check_controller(v, pr);
    check_plant(v, pr, 0);
    check_actuator(v, pr);
    check_h_max(v, pr);
}

static void problems_clear(FtcProblems *pr) {
    pr->count = 0;
    pr->len = 0;
    pr->text[0] = '\0';
}

/* The text of the exception Controller._compile raises for invalid parameters (it
 * checks the plant, the actuator, h_max and then the controller constants, stopping
 * at the first group that fails); 0 when the parameters are valid. */
static int compile_error(const double *v, FtcProblems *pr, char *out, size_t size) {
    problems_clear(pr);
    check_plant(v, pr, 1);
    if (pr->count) {
        snprintf(out, size, "%s", pr->text);
        return 1;
    }
    check_actuator(v, pr);
    if (pr->count) {
        snprintf(out, size, "%s: %d invalid parameter(s): %s", MODEL_IDENTIFIER_STRING,
                 pr->count, pr->text);
        return 1;
    }
    check_h_max(v, pr);
    if (pr->count) {
        snprintf(out, size, "%s", pr->text);
        return 1;
    }
    check_controller(v, pr);
    if (pr->count) {
        snprintf(out, size, "%d invalid controller parameter(s): %s", pr->count, pr->text);
        return 1;
    }
    return 0;
}

/* x ** 2 as Python computes it for a float (libm pow, which is not always x * x). */
static double py_square(double x) {
    volatile double two = 2.0;  /* keeps the compiler from folding pow(x, 2) into x * x */
    return pow(x, two);
}

/* ControlLaw.__init__ and make_nominal on checked parameters. */
static void compile(const double *v, Law *L) {
    int i;
    memset(L, 0, sizeof *L);
    L->mode = (int)v[VR_mode];
    for (i = 0; i < 2; i++) {
        L->K1[i] = v[VR_K1_1 + i];
        L->K2[i] = v[VR_K2_1 + i];
        L->K3[i] = v[VR_K3_1 + i];
        L->Kp[i] = v[VR_Kp_1 + i];
        L->Kd[i] = v[VR_Kd_1 + i];
        L->sigma[i] = v[VR_sigma_1 + i];
        L->sigma_t[i] = v[VR_sigma_tau_1 + i];
        L->Gd[i] = v[VR_Gamma_d_1 + i];
        L->dd[i] = v[VR_delta_d_1 + i];
        L->gchi[i] = v[VR_gamma_chi_1 + i];
        L->chi_min[i] = v[VR_chi_min_1 + i];
        L->chi_max[i] = v[VR_chi_max_1 + i];
        L->Lbar[i] = v[VR_Lambda_bar_1 + i];
        L->v0[i] = v[VR_v0_1 + i];
        L->chi0[i] = v[VR_chi0_1 + i];
        L->tau_scale[i] = v[VR_rbf_tau_scale_1 + i];
        L->u_M[i] = v[VR_u_M_1 + i];
        L->k[i] = v[VR_k_1 + i];
        L->r[i] = v[VR_r_1 + i];
        L->zl[i] = v[VR_zeta_l_1 + i];
        L->zr[i] = v[VR_zeta_r_1 + i];
    }
    L->c = v[VR_c];
    L->alpha2 = v[VR_alpha2];
    L->beta2 = L->mode == MODE_FDSC ? 0.0 : v[VR_beta2];
    L->b_a = v[VR_b_a];
    L->b_l = v[VR_b_l];
    L->b_inf = v[VR_b_inf];
    L->qp = v[VR_ft_q] / v[VR_ft_p];
    L->leak = v[VR_leak_sign_d];
    L->sgn_width = v[VR_sgn_width];
    L->barrier_floor = v[VR_barrier_floor];
    L->freeze_sat = v[VR_freeze_sat];
    L->h_max = v[VR_h_max];
    L->use_W = L->mode == MODE_FFDSC || L->mode == MODE_FDSC || L->mode == MODE_UNCOMPENSATED;
    L->use_Wt = L->mode == MODE_FFDSC || L->mode == MODE_FDSC;
    L->a2O_from_a2I = v[VR_a2O_from_a2I] != 0.0;
    L->paper_eq50 = v[VR_paper_eq50] != 0.0;
    L->gam_W = -v[VR_sign_W] * v[VR_Gamma];
    L->gam_Wt = L->use_Wt ? -v[VR_sign_Wtau] * v[VR_Gamma_tau] : 0.0;
    {
        double c = v[VR_rbf_centre], w2 = py_square(v[VR_rbf_width]);
        L->mu_m = -2.0 / w2 * c;
        L->mu_sq = 8.0 * (c * c) / w2;  /* np.sum of 8 equal c*c (pairwise: exact 8 c^2) */
        L->inv_w2 = 1.0 / w2;
    }
    {
        double m1 = v[VR_m1], m2 = v[VR_m2], l1 = v[VR_l1], lc1 = v[VR_lc1];
        double lc2 = v[VR_lc2], I1 = v[VR_I1], I2 = v[VR_I2], g = v[VR_g];
        double arm = L->paper_eq50 ? lc2 : lc1;
        L->Ma = m1 * py_square(lc1) + m2 * (py_square(l1) + py_square(lc2)) + I1 + I2;
        L->Mb = m2 * l1 * lc2;
        L->Md = m2 * py_square(lc2) + I2;
        L->G12c = m2 * lc2 * g;
        L->G1c = (m1 * arm + m2 * l1) * g;
    }
}

/* ------------------------------------------------------------------ the control law */

static void read_inputs(const double *v, Inputs *u) {
    int i;
    for (i = 0; i < 2; i++) {
        u->q[i] = v[VR_q_1 + i];
        u->dq[i] = v[VR_dq_1 + i];
        u->yd[i] = v[VR_yd_1 + i];
        u->dyd[i] = v[VR_dyd_1 + i];
        u->ddyd[i] = v[VR_ddyd_1 + i];
        u->tsd[i] = v[VR_tau_sd_1 + i];
        u->phi[i] = v[VR_phi_1 + i];
    }
}

/* b1(t) = b_a exp(-b_l t) + b_inf and its first two derivatives (barrier). */
static void barrier(const Law *L, double t, double *b1, double *db1, double *ddb1) {
    double e = L->b_a * exp(-L->b_l * t);
    *b1 = e + L->b_inf;
    *db1 = -L->b_l * e;
    *ddb1 = L->b_l * L->b_l * e;
}

static double b1_of(const Law *L, double t) {
    return L->b_a * exp(-L->b_l * t) + L->b_inf;
}

/* ControlLaw.stage1: e1, kb, a1, da1, e2 at time t. */
static void stage1(const Law *L, double t, const Inputs *u, Stage1 *s) {
    double b1, db1, ddb1;
    int i;
    barrier(L, t, &b1, &db1, &ddb1);
    {
        double r = db1 / b1;
        double rr = ddb1 / b1 - r * r;
        double b1sq = b1 * b1;
        double floor_ = L->barrier_floor * b1sq;
        for (i = 0; i < 2; i++) {
            double e = u->q[i] - u->yd[i];
            double de = u->dq[i] - u->dyd[i];
            double den = b1sq - e * e;
            double a;
            if (den <= floor_) den = floor_;
            a = -L->K1[i] * e + e * r + u->dyd[i];
            s->e1[i] = e;
            s->kb[i] = e / den;
            s->a1[i] = a;
            s->da1[i] = -L->K1[i] * de + de * r + e * rr + u->ddyd[i];
            s->e2[i] = u->dq[i] - a;
        }
    }
}

/* One column of ControlLaw.activations: S_n = exp(-(mu2_n . z + (|z|^2/eta^2 + |mu|^2/eta^2)))
 * for the 256 corner centres. Node n has centre coordinate k at +rbf_centre when bit
 * (7 - k) of n is set (rbf_centres); mu2_n . z is summed over k = 0..7 in order, so the
 * partial sums of the first k inputs are shared by the nodes with the same top k bits. */
static void rbf_column(const Law *L, const double z[8], double *restrict S) {
    double p[8], zsq = 0.0, term;
    int k, i, size;
    for (k = 0; k < 8; k++) {
        zsq += z[k] * z[k];
        p[k] = L->mu_m * z[k];  /* mu2 entry -mu_m for a centre coordinate -rbf_centre */
    }
    term = zsq * L->inv_w2 + L->mu_sq;
    S[0] = 0.0;
    for (k = 0, size = 1; k < 8; k++, size *= 2) {
        for (i = size - 1; i >= 0; i--) {  /* in place: writes 2i, 2i+1 >= i */
            double acc = S[i];
            S[2 * i + 1] = acc + p[k];
            S[2 * i] = acc - p[k];
        }
    }
    for (i = 0; i < NODES; i++) S[i] = exp(-(S[i] + term));
}

/* S(Z) in S[0..255], S(Z_tau) in S[256..511]; s = stage1 at the step start. */
static void activations(const Law *L, const Stage1 *s, const Inputs *u, double *S) {
    double z[8], zt[8];
    z[0] = zt[0] = u->q[0];
    z[1] = zt[1] = u->q[1];
    z[2] = zt[2] = u->dq[0];
    z[3] = zt[3] = u->dq[1];
    z[4] = s->a1[0];
    z[5] = s->a1[1];
    z[6] = s->da1[0];
    z[7] = s->da1[1];
    zt[4] = s->e1[0];
    zt[5] = s->e1[1];
    zt[6] = u->tsd[0] * L->tau_scale[0];
    zt[7] = u->tsd[1] * L->tau_scale[1];
    rbf_column(L, z, S);
    rbf_column(L, zt, S + NODES);
}

/* plant_model.mass_matrix, coriolis_matrix, gravity of the held q, dq. */
static void nominal(const Law *L, const Inputs *u, Nominal *nm) {
    double c2 = cos(u->q[1]);
    double h = L->Mb * sin(u->q[1]);
    double dq1 = u->dq[0], dq2 = u->dq[1];
    double g12 = L->G12c * cos(u->q[0] + u->q[1]);
    nm->M[0][0] = L->Ma + 2.0 * L->Mb * c2;
    nm->M[0][1] = nm->M[1][0] = L->Md + L->Mb * c2;
    nm->M[1][1] = L->Md;
    nm->C[0][0] = -h * dq2;
    nm->C[0][1] = L->paper_eq50 ? -h * dq1 : -h * (dq1 + dq2);
    nm->C[1][0] = h * dq1;
    nm->C[1][1] = 0.0;
    nm->G[0] = L->G1c * cos(u->q[0]) + g12;
    nm->G[1] = g12;
}

/* Virtual control a2I of ControlLaw.stage12 (eq. 27, or eq. 23 in mode mb); f = the
 * network terms W^T S(Z) (+ W_tau^T S(Z_tau)) at the state xh belongs to. */
static void virtual_control(const Law *L, const Stage1 *s, const Inputs *u,
                            const Nominal *nm, const double *xh, const double f[2],
                            double a2I[2]) {
    int i;
    if (L->mode == MODE_MB) {
        for (i = 0; i < 2; i++) {
            double e2 = s->e2[i], sgn;
            double model = (nm->C[i][0] * s->a1[0] + nm->C[i][1] * s->a1[1]) + nm->G[i] +
                           (nm->M[i][0] * s->da1[0] + nm->M[i][1] * s->da1[1]);
            if (L->sgn_width > 0.0)
                sgn = tanh(e2 / L->sgn_width);
            else
                sgn = e2 > 0.0 ? 1.0 : e2 < 0.0 ? -1.0 : e2;  /* np.sign (0 and nan kept) */
            a2I[i] = -L->K2[i] * e2 - s->kb[i] + model - L->Lbar[i] * sgn - u->phi[i];
        }
        return;
    }
    for (i = 0; i < 2; i++) {
        a2I[i] = -L->K2[i] * s->e2[i] - s->kb[i] - xh[X_LH + i];
        if (L->use_W) a2I[i] = a2I[i] + f[i];
    }
}

/* ControlLaw.rhs for the first 8 states (v, a2O, Lambda_hat, chi). */
static void head_rhs(const Law *L, const Stage1 *s, const Inputs *u, const double *xh,
                     const double a2I[2], const double psd[2], double out[8]) {
    int i;
    for (i = 0; i < 2; i++) {
        double v = xh[X_V + i], a2O = xh[X_A2O + i], lh = xh[X_LH + i], chi = xh[X_CHI + i];
        double e2 = s->e2[i];
        double y2 = a2O - a2I[i];
        double da2O = -L->alpha2 * y2;
        double e3, wbar, ch, dchi;
        if (L->beta2 != 0.0) da2O -= L->beta2 * copysign(pow(fabs(y2), L->qp), y2);
        e3 = u->tsd[i] - a2O;
        wbar = -L->K3[i] * e3 - e2 + psd[i] * L->c * v + da2O;
        /* N(chi) of eq. 38 at chi projected onto [chi_min, chi_max] (Python min/max) */
        ch = chi;
        if (L->chi_min[i] > ch) ch = L->chi_min[i];
        if (L->chi_max[i] < ch) ch = L->chi_max[i];
        out[X_V + i] = -L->c * v + ch * ch * cos(ch) * wbar;
        out[X_A2O + i] = da2O;
        out[X_LH + i] = L->mode != MODE_MB ? L->Gd[i] * (e2 + L->leak * L->dd[i] * lh) : 0.0;
        dchi = L->gchi[i] * e3 * wbar;
        if ((chi <= L->chi_min[i] && dchi < 0.0) || (chi >= L->chi_max[i] && dchi > 0.0))
            dchi = 0.0;
        out[X_CHI + i] = dchi;
    }
}

/* actuator_model._logcosh1, iota_scalar, p_sd_scalar */
static double logcosh1(double x) {
    double ax = fabs(x);
    return ax + log1p(exp(-2.0 * ax)) - LN2;
}

static double clip_v(double v, double lo, double hi) {  /* min(max(v, lo), hi) */
    if (lo > v) v = lo;
    if (hi < v) v = hi;
    return v;
}

static double p_sd(const Law *L, int i, double v) {
    double k = L->k[i], r = L->r[i], zl = L->zl[i], zr = L->zr[i];
    double vc = clip_v(v, -zl - REACH / r, zr + REACH / r);
    double iota = k * v + k / (2.0 * r) * (logcosh1(r * (vc - zr)) - logcosh1(r * (vc + zl))) +
                  0.5 * k * (zl - zr);
    double diota = k + 0.5 * k * (tanh(r * (vc - zr)) - tanh(r * (vc + zl)));
    double th = tanh(iota / L->u_M[i]);
    return (1.0 - th * th) * diota;
}

/* pd_law: v = -Kp e1 - Kd de1 */
static void pd_command(const Law *L, const Inputs *u, double out[2]) {
    int i;
    for (i = 0; i < 2; i++)
        out[i] = -L->Kp[i] * (u->q[i] - u->yd[i]) - L->Kd[i] * (u->dq[i] - u->dyd[i]);
}

/* ------------------------------------------------------------------ network passes */
/* W is 256 x 2 row-major (W[n][j] at W[2n + j]); one S column is shared by both joints.
 * g, sg, e2 are per joint: -sign Gamma, sigma and e2 (all three 0 for a frozen joint,
 * which makes its update exactly +0 as upd[:, :, j] = 0 does). */

/* dW_nj/dt = -sign Gamma (S_n e2_j + sigma_j W_nj) (eq. 30, 31): the one rate both the
 * Heun passes below and the Model Exchange derivatives use. */
static double weight_rate(double g, double sn, double e2, double sg, double w) {
    return g * (sn * e2 + sg * w);
}

/* Every weight rate of one network at W (Model Exchange). */
static void weight_rates(const double *restrict S, const double *restrict W, const double g[2],
                         const double sg[2], const double e2[2], double *restrict dW) {
    int n;
    for (n = 0; n < NODES; n++) {
        dW[2 * n] = weight_rate(g[0], S[n], e2[0], sg[0], W[2 * n]);
        dW[2 * n + 1] = weight_rate(g[1], S[n], e2[1], sg[1], W[2 * n + 1]);
    }
}

/* acc_j = sum_n S_n W_nj */
static void net_dot(const double *restrict S, const double *restrict W, double acc[2]) {
    double a0 = 0.0, a1 = 0.0;
    int n;
    for (n = 0; n < NODES; n++) {
        a0 += S[n] * W[2 * n];
        a1 += S[n] * W[2 * n + 1];
    }
    acc[0] = a0;
    acc[1] = a1;
}

/* First Heun evaluation: k1 = g (S e2a + sg W); returns acc_j = sum_n S_n (W + dt k1)_nj,
 * the network term at the predictor state. */
static void net_pass_a(const double *restrict S, const double *restrict W, const double g[2],
                       const double sg[2], const double e2a[2], double dt, double acc[2]) {
    double a0 = 0.0, a1 = 0.0;
    const double g0 = g[0], g1 = g[1], s0 = sg[0], s1 = sg[1], e0 = e2a[0], e1 = e2a[1];
    int n;
    for (n = 0; n < NODES; n++) {
        double sn = S[n], w0 = W[2 * n], w1 = W[2 * n + 1];
        double k0 = weight_rate(g0, sn, e0, s0, w0), k1 = weight_rate(g1, sn, e1, s1, w1);
        a0 += sn * (w0 + dt * k0);
        a1 += sn * (w1 + dt * k1);
    }
    acc[0] = a0;
    acc[1] = a1;
}

/* Second evaluation and the trapezoid: dst = W + dt/2 (k1 + k2), k2 at the predictor;
 * returns acc_j = sum_n S_n dst_nj (the network term of the next substep). src may equal
 * dst (each entry is read before it is written). */
static void net_pass_b(const double *S, const double *src, double *dst, const double g[2],
                       const double sg[2], const double e2a[2], const double e2b[2], double dt,
                       double acc[2]) {
    double a0 = 0.0, a1 = 0.0, hdt = 0.5 * dt;
    const double g0 = g[0], g1 = g[1], s0 = sg[0], s1 = sg[1];
    const double ea0 = e2a[0], ea1 = e2a[1], eb0 = e2b[0], eb1 = e2b[1];
    int n;
    for (n = 0; n < NODES; n++) {
        double sn = S[n], w0 = src[2 * n], w1 = src[2 * n + 1];
        double k10 = weight_rate(g0, sn, ea0, s0, w0), k11 = weight_rate(g1, sn, ea1, s1, w1);
        double x0 = w0 + dt * k10, x1 = w1 + dt * k11;
        double k20 = weight_rate(g0, sn, eb0, s0, x0), k21 = weight_rate(g1, sn, eb1, s1, x1);
        double n0 = w0 + hdt * (k10 + k20), n1 = w1 + hdt * (k11 + k21);
        dst[2 * n] = n0;
        dst[2 * n + 1] = n1;
        a0 += sn * n0;
        a1 += sn * n1;
    }
    acc[0] = a0;
    acc[1] = a1;
}

/* 1 if an entry is not finite (0 * x is NaN exactly for x = +-inf, NaN), else 0. */
static int any_non_finite(const double *x, int n) {
    double acc = 0.0;
    int i;
    for (i = 0; i < n; i++) acc += 0.0 * x[i];
    return acc != acc;
}

/* ------------------------------------------------------------------ messages */

/* Python repr of a list of floats: "[0.1, nan, 2.0]" */
static const char *repr_list(char *out, size_t size, const double *x, int n) {
    size_t len = 0;
    int i;
    out[0] = '\0';
    len += (size_t)snprintf(out, size, "[");
    for (i = 0; i < n && len < size; i++) {
        char b[32];
        len += (size_t)snprintf(out + len, size - len, "%s%s", i ? ", " : "", ftc_repr(b, x[i]));
    }
    if (len < size) snprintf(out + len, size - len, "]");
    return out;
}

/* ------------------------------------------------------------------ FtcModel */

static void reset(void *state) {
    memset(state, 0, sizeof(ControllerState));
}

/* ControlLaw.initial_state and ControlLaw.v at t0 (law compiled). */
static void initial_state(ControllerState *st, double t0, const Inputs *u) {
    const Law *L = &st->law;
    double *x = st->x;
    int i;
    memset(x, 0, sizeof st->x);
    for (i = 0; i < 2; i++) {
        x[X_V + i] = L->v0[i];
        x[X_CHI + i] = L->chi0[i];
    }
    if (L->a2O_from_a2I && L->mode != MODE_PD) {
        Stage1 s;
        Nominal nm;
        double f[2] = {0.0, 0.0}, a2I[2];
        stage1(L, t0, u, &s);
        if (L->mode == MODE_MB) nominal(L, u, &nm);
        if (L->use_W) {  /* W = W_tau = 0: f = S . 0 (NaN only if S is) */
            double S[2 * NODES], ft[2];
            activations(L, &s, u, S);
            net_dot(S, x + X_W, f);
            if (L->use_Wt) {
                net_dot(S + NODES, x + X_WT, ft);
                f[0] = f[0] + ft[0];
                f[1] = f[1] + ft[1];
            }
        }
        virtual_control(L, &s, u, &nm, x, f, a2I);
        x[X_A2O] = a2I[0];
        x[X_A2O + 1] = a2I[1];
    }
    if (L->mode == MODE_PD) {
        pd_command(L, u, st->v_hold);
    } else {
        st->v_hold[0] = x[X_V];
        st->v_hold[1] = x[X_V + 1];
    }
}

static FtcStatus initialize(double *v, void *state, double t0, const FtcLog *log) {
    ControllerState *st = (ControllerState *)state;
    Inputs u;
    char names[256], buf[640];
    size_t len = 0;
    int i, bad = 0;
    compile(v, &st->law);
    names[0] = '\0';
    for (i = 0; i < N_INPUTS; i++) {
        if (!isfinite(v[i]) && len < sizeof names) {
            len += (size_t)snprintf(names + len, sizeof names - len, "%s%s", bad ? ", " : "",
                                    MODEL_VARS[i].name);
            bad++;
        }
    }
    if (bad) {
        ftc_log(log, FTC_ERROR, "%s: inputs %s are not finite at initialisation",
                MODEL_IDENTIFIER_STRING, names);
        return FTC_ERROR;
    }
    read_inputs(v, &u);
    initial_state(st, t0, &u);
    st->t0 = t0;
    st->pd_k = 0.0;
    for (i = 0; i < 8; i++) {
        if (!isfinite(st->x[i])) {
            char tb[32];
            ftc_log(log, FTC_ERROR, "%s at t = %s: initial state is not finite (%s)",
                    MODEL_IDENTIFIER_STRING, ftc_repr(tb, t0), repr_list(buf, sizeof buf, st->x, 8));
            return FTC_ERROR;
        }
    }
    st->started = 1;
    return FTC_OK;
}

static double norm(const double *x) {  /* np.linalg.norm of 512 entries (two lanes) */
    double a0 = 0.0, a1 = 0.0;
    int n;
    for (n = 0; n < NODES; n++) {
        a0 += x[2 * n] * x[2 * n];
        a1 += x[2 * n + 1] * x[2 * n + 1];
    }
    return sqrt(a0 + a1);
}

static void outputs(double *v, void *state, double t, int initialized, const FtcLog *log) {
    ControllerState *st = (ControllerState *)state;
    const Law *L = &st->law;
    const double *x = st->x;
    double b1, e1[2], m0, m1;
    int i;
    if (!initialized) {
        /* Initialisation mode: outputs of the initial state, NaN while invalid. */
        FtcProblems pr;
        Inputs u;
        char why[sizeof pr.text + 64];
        if (compile_error(v, &pr, why, sizeof why)) {
            for (i = 0; i < 2; i++) {
                v[VR_v_1 + i] = NAN;
                v[VR_e1_1 + i] = NAN;
                v[VR_b1_1 + i] = NAN;
            }
            v[VR_constraint_margin] = NAN;
            if (!st->warned) {
                st->warned = 1;
                ftc_log(log, FTC_WARNING, "%s: outputs are NaN until the parameters are valid "
                        "(%s)", MODEL_IDENTIFIER_STRING, why);
            }
            return;
        }
        compile(v, &st->law);
        read_inputs(v, &u);
        initial_state(st, t, &u);
    }
    b1 = b1_of(L, t);
    e1[0] = v[VR_q_1] - v[VR_yd_1];
    e1[1] = v[VR_q_2] - v[VR_yd_2];
    for (i = 0; i < 2; i++) {
        v[VR_v_1 + i] = L->mode == MODE_PD ? st->v_hold[i] : x[X_V + i];
        v[VR_e1_1 + i] = e1[i];
        v[VR_b1_1 + i] = b1;
        v[VR_a2O_1 + i] = x[X_A2O + i];
        v[VR_Lambda_hat_1 + i] = x[X_LH + i];
        v[VR_chi_1 + i] = x[X_CHI + i];
    }
    m0 = (b1 - fabs(e1[0])) / b1;
    m1 = (b1 - fabs(e1[1])) / b1;
    v[VR_constraint_margin] = m1 < m0 ? m1 : m0;  /* Python min(): first unless second < */
    v[VR_barrier_reached] = st->reached ? 1.0 : 0.0;
    v[VR_norm_W] = norm(x + X_W);
    v[VR_norm_Wtau] = norm(x + X_WT);
}

/* ------------------------------------------------------------------ the step */

/* What the law holds over a communication step (or, in Model Exchange, evaluates at
 * each instant): p_SD(v), the frozen joints' rates and the activations S. */
typedef struct {
    double S[2 * NODES];     /* S(Z), S(Z_tau) (filled when the networks are used) */
    double psd[2];
    double gW[2], sW[2], gT[2], sT[2];
    int frozen[2];
    Nominal nm;              /* mode mb */
    Stage1 s;                /* stage1 at the time the terms are held */
} Held;

/* 1 if every input is finite; else logs them all (the step is discarded). */
static int inputs_finite(const double *v, double t, const FtcLog *log) {
    char tb[32], buf[640];
    int i;
    for (i = 0; i < N_INPUTS; i++) {
        if (!isfinite(v[i])) {
            ftc_log(log, FTC_ERROR, "%s at t = %s: inputs is not finite (%s)",
                    MODEL_IDENTIFIER_STRING, ftc_repr(tb, t), repr_list(buf, sizeof buf, v,
                                                                         N_INPUTS));
            return 0;
        }
    }
    return 1;
}

/* The barrier latch: 1 once |e1| >= b1(t) (the warning is given when it is set). */
static int barrier_latch(const Law *L, const Inputs *u, double t, int reached,
                         const FtcLog *log) {
    char tb[32], bb[32], fb[32], buf[640];
    double e[2], b1;
    if (reached) return 1;
    b1 = b1_of(L, t);
    e[0] = fabs(u->q[0] - u->yd[0]);
    e[1] = fabs(u->q[1] - u->yd[1]);
    if (!((e[1] > e[0] ? e[1] : e[0]) >= b1)) return 0;
    if (L->mode == MODE_PD)  /* the PD law has no barrier term: nothing is clamped */
        ftc_log(log, FTC_WARNING, "%s at t = %s: |e1| = %s reached the output constraint "
                "b1 = %s: constraint_margin <= 0; mode pd has no barrier term (its command "
                "-Kp e1 - Kd de1 does not see b1)", MODEL_IDENTIFIER_STRING, ftc_repr(tb, t),
                repr_list(buf, sizeof buf, e, 2), ftc_repr(bb, b1));
    else
        ftc_log(log, FTC_WARNING, "%s at t = %s: |e1| = %s reached the output constraint "
                "b1 = %s: constraint_margin <= 0; the barrier term is clamped "
                "(barrier_floor = %s) so values stay finite", MODEL_IDENTIFIER_STRING,
                ftc_repr(tb, t), repr_list(buf, sizeof buf, e, 2), ftc_repr(bb, b1),
                ftc_repr(fb, L->barrier_floor));
    return 1;
}

/* Mode pd: the PD torque of the inputs becomes the held command. */
static FtcStatus hold_pd(ControllerState *st, const Inputs *u, double t, const FtcLog *log) {
    char tb[32], buf[640];
    double vh[2];
    pd_command(&st->law, u, vh);
    if (!isfinite(vh[0]) || !isfinite(vh[1])) {
        ftc_log(log, FTC_ERROR, "%s at t = %s: PD command v is not finite (%s)",
                MODEL_IDENTIFIER_STRING, ftc_repr(tb, t), repr_list(buf, sizeof buf, vh, 2));
        return FTC_DISCARD;
    }
    st->v_hold[0] = vh[0];
    st->v_hold[1] = vh[1];
    return FTC_OK;
}

/* The held terms at (t, x) and the inputs. */
static void hold_terms(const Law *L, const double *x, const Inputs *u, double t, Held *hd) {
    int i;
    for (i = 0; i < 2; i++) hd->psd[i] = p_sd(L, i, x[X_V + i]);
    if (L->mode == MODE_MB) nominal(L, u, &hd->nm);
    for (i = 0; i < 2; i++) {
        int frozen = L->freeze_sat > 0.0 && fabs(u->tsd[i]) >= L->freeze_sat * L->u_M[i];
        hd->frozen[i] = frozen;
        hd->gW[i] = frozen ? 0.0 : L->gam_W;
        hd->sW[i] = frozen ? 0.0 : L->sigma[i];
        hd->gT[i] = frozen ? 0.0 : L->gam_Wt;
        hd->sT[i] = frozen ? 0.0 : L->sigma_t[i];
    }
    if (L->use_W) {
        stage1(L, t, u, &hd->s);
        activations(L, &hd->s, u, hd->S);
    }
}

/* Where one Heun substep reads the weights from and the network terms at them. */
typedef struct {
    const double *W, *T;     /* the committed state, then the work copy */
    double fa[2], fta[2];    /* S . W, S_tau . W_tau at them */
} Nets;

/* One Heun substep of [tk, tk + dt] on xw (head states in xw[0..7], weights written to
 * xw + X_W, xw + X_WT; the first pass reads them from nets). */
static void heun_substep(const Law *L, const Held *hd, const Inputs *u, double tk, double dt,
                         double *xw, Nets *nets) {
    double f[2], a2I[2], k1[8], k2[8], x2h[8], e2a[2], e2b[2];
    double fb[2] = {0.0, 0.0}, ftb[2] = {0.0, 0.0};
    Stage1 s, sb;
    int i;
    stage1(L, tk, u, &s);
    for (i = 0; i < 2; i++) f[i] = L->use_Wt ? nets->fa[i] + nets->fta[i] : nets->fa[i];
    virtual_control(L, &s, u, &hd->nm, xw, f, a2I);
    head_rhs(L, &s, u, xw, a2I, hd->psd, k1);
    for (i = 0; i < 8; i++) x2h[i] = xw[i] + dt * k1[i];
    for (i = 0; i < 2; i++) e2a[i] = hd->frozen[i] ? 0.0 : s.e2[i];
    if (L->use_W) {
        net_pass_a(hd->S, nets->W, hd->gW, hd->sW, e2a, dt, fb);
        if (L->use_Wt) net_pass_a(hd->S + NODES, nets->T, hd->gT, hd->sT, e2a, dt, ftb);
    }
    stage1(L, tk + dt, u, &sb);
    for (i = 0; i < 2; i++) f[i] = L->use_Wt ? fb[i] + ftb[i] : fb[i];
    virtual_control(L, &sb, u, &hd->nm, x2h, f, a2I);
    head_rhs(L, &sb, u, x2h, a2I, hd->psd, k2);
    for (i = 0; i < 2; i++) e2b[i] = hd->frozen[i] ? 0.0 : sb.e2[i];
    if (L->use_W) {
        net_pass_b(hd->S, nets->W, xw + X_W, hd->gW, hd->sW, e2a, e2b, dt, nets->fa);
        nets->W = xw + X_W;
        if (L->use_Wt) {
            net_pass_b(hd->S + NODES, nets->T, xw + X_WT, hd->gT, hd->sT, e2a, e2b, dt,
                       nets->fta);
            nets->T = xw + X_WT;
        }
    }
    for (i = 0; i < 8; i++) xw[i] = xw[i] + 0.5 * dt * (k1[i] + k2[i]);
}

/* 1 if the parts of x the law integrates are finite; else names the others. */
static int state_finite(const Law *L, const double *x, double t, const char *when,
                        const FtcLog *log) {
    char tb[32], buf[640];
    int bad[6], nbad = 0, p;
    size_t len = 0;
    for (p = 0; p < 6; p++) {  /* W, W_tau: only where integrated (else kept) */
        int live = p < 4 || (p == 4 && L->use_W) || (p == 5 && L->use_Wt);
        bad[p] = live && any_non_finite(x + PARTS[p].start, PARTS[p].len);
        nbad += bad[p];
    }
    if (!nbad) return 1;
    buf[0] = '\0';
    for (p = 0; p < 6; p++)
        if (bad[p] && len < sizeof buf)
            len += (size_t)snprintf(buf + len, sizeof buf - len, "%s%s", len ? ", " : "",
                                    PARTS[p].name);
    ftc_log(log, FTC_ERROR, "%s at t = %s: state %s is not finite %s",
            MODEL_IDENTIFIER_STRING, ftc_repr(tb, t), buf, when);
    return 0;
}

/* ceil(h / h_max - 1e-9) Heun substeps (at least 1), or 0 (logged) if too many. */
static long substeps(const Law *L, double t, double h, double *dt, const FtcLog *log) {
    char tb[32], hb[32], mb[32];
    double nd = ceil(h / L->h_max - 1e-9);
    if (!(nd >= 1.0)) nd = 1.0;
    if (!(nd <= MAX_SUBSTEPS)) {
        ftc_log(log, FTC_ERROR, "%s at t = %s: step size h = %s needs more than %.0f "
                "substeps of h_max = %s", MODEL_IDENTIFIER_STRING, ftc_repr(tb, t),
                ftc_repr(hb, h), MAX_SUBSTEPS, ftc_repr(mb, L->h_max));
        return 0;
    }
    *dt = h / nd;
    return (long)nd;
}

/* The law's states over [t, t + h], committed only if they stay finite. */
static FtcStatus integrate(ControllerState *st, const Inputs *u, double t, double h,
                           const FtcLog *log) {
    const Law *L = &st->law;
    double xw[N_STATE];      /* the state being integrated (committed when finite) */
    double dt;
    Held hd;
    Nets nets = {NULL, NULL, {0.0, 0.0}, {0.0, 0.0}};
    long n = substeps(L, t, h, &dt, log), k;
    if (n == 0) return FTC_DISCARD;
    memcpy(xw, st->x, 8 * sizeof(double));
    nets.W = st->x + X_W;
    nets.T = st->x + X_WT;
    hold_terms(L, st->x, u, t, &hd);
    if (L->use_W) {
        net_dot(hd.S, nets.W, nets.fa);
        if (L->use_Wt) net_dot(hd.S + NODES, nets.T, nets.fta);
    }
    for (k = 0; k < n; k++) heun_substep(L, &hd, u, t + (double)k * dt, dt, xw, &nets);
    if (!state_finite(L, xw, t, "after the step", log)) return FTC_DISCARD;
    memcpy(st->x, xw, 8 * sizeof(double));
    if (L->use_W) memcpy(st->x + X_W, xw + X_W, 2 * NODES * sizeof(double));
    if (L->use_Wt) memcpy(st->x + X_WT, xw + X_WT, 2 * NODES * sizeof(double));
    return FTC_OK;
}

static FtcStatus do_step(double *v, void *state, double t, double h, const FtcLog *log) {
    ControllerState *st = (ControllerState *)state;
    Inputs u;
    FtcStatus result;
    int reached;
    if (!inputs_finite(v, t, log)) return FTC_DISCARD;
    read_inputs(v, &u);
    /* The latch is committed with the step: a discarded step leaves it (and the whole
     * state) as it was, where Python keeps it set. */
    reached = barrier_latch(&st->law, &u, t, st->reached, log);
    result = st->law.mode == MODE_PD ? hold_pd(st, &u, t, log) : integrate(st, &u, t, h, log);
    if (result == FTC_OK) st->reached = reached;
    return result;
}

/* ------------------------------------------------------------------ Model Exchange */

typedef char check_states[N_STATES == N_STATE && N_EVENT_INDICATORS == 12 ? 1 : -1];

static void get_states(const void *state, double *x) {
    memcpy(x, ((const ControllerState *)state)->x, N_STATE * sizeof(double));
}

static void set_states(void *state, const double *x) {
    memcpy(((ControllerState *)state)->x, x, N_STATE * sizeof(double));
}

static void nominals(const void *state, double *nominal) {
    int i;
    (void)state;  /* the model description declares 1.0 for every state */
    for (i = 0; i < N_STATE; i++) nominal[i] = 1.0;
}

/* dx/dt = f(t, x, inputs): the rates the Heun step integrates, with S, p_SD(v), the
 * frozen joints and the nominal model at this instant (the CS step holds them at the
 * step start). Mode pd integrates nothing. */
static FtcStatus derivatives(const double *v, const void *state, double t, double *dx,
                             const FtcLog *log) {
    const ControllerState *st = (const ControllerState *)state;
    const Law *L = &st->law;
    const double *x = st->x;
    double f[2] = {0.0, 0.0}, ft[2] = {0.0, 0.0}, a2I[2], e2[2];
    Inputs u;
    Held hd;
    int i;
    memset(dx, 0, N_STATE * sizeof(double));
    if (!inputs_finite(v, t, log)) return FTC_DISCARD;
    if (L->mode == MODE_PD) return FTC_OK;
    if (!state_finite(L, x, t, "(derivatives asked for)", log)) return FTC_DISCARD;
    read_inputs(v, &u);
    hold_terms(L, x, &u, t, &hd);
    stage1(L, t, &u, &hd.s);
    if (L->use_W) {
        net_dot(hd.S, x + X_W, f);
        if (L->use_Wt) net_dot(hd.S + NODES, x + X_WT, ft);
    }
    for (i = 0; i < 2; i++) f[i] = L->use_Wt ? f[i] + ft[i] : f[i];
    virtual_control(L, &hd.s, &u, &hd.nm, x, f, a2I);
    head_rhs(L, &hd.s, &u, x, a2I, hd.psd, dx);
    for (i = 0; i < 2; i++) e2[i] = hd.frozen[i] ? 0.0 : hd.s.e2[i];
    if (L->use_W) weight_rates(hd.S, x + X_W, hd.gW, hd.sW, e2, dx + X_W);
    if (L->use_Wt) weight_rates(hd.S + NODES, x + X_WT, hd.gT, hd.sT, e2, dx + X_WT);
    if (any_non_finite(dx, N_STATE)) {
        char tb[32];
        ftc_log(log, FTC_ERROR, "%s at t = %s: derivatives are not finite",
                MODEL_IDENTIFIER_STRING, ftc_repr(tb, t));
        return FTC_DISCARD;
    }
    return FTC_OK;
}

/* The switches of the law as zero crossings (components/controller/README.md). */
static void indicators(const double *v, const void *state, double t, double *z) {
    const ControllerState *st = (const ControllerState *)state;
    const Law *L = &st->law;
    double b1 = b1_of(L, t), b1sq = b1 * b1;
    Inputs u;
    Stage1 s;
    int i;
    read_inputs(v, &u);
    stage1(L, t, &u, &s);
    for (i = 0; i < 2; i++) {
        double e = u.q[i] - u.yd[i];
        double chi = st->x[X_CHI + i];
        z[i] = b1 - fabs(e);
        z[2 + i] = (b1sq - e * e) - L->barrier_floor * b1sq;
        z[4 + i] = L->freeze_sat > 0.0 ? fabs(u.tsd[i]) - L->freeze_sat * L->u_M[i] : 1.0;
        z[6 + i] = chi - L->chi_min[i];
        z[8 + i] = L->chi_max[i] - chi;
        z[10 + i] = L->mode == MODE_MB && !(L->sgn_width > 0.0) ? s.e2[i] : 1.0;
    }
}

/* At every event: the barrier latch; in mode pd the PD torque is sampled and held at
 * the time events t0 + k h_max (the CS holds it over each communication step). */
static FtcStatus event_update(double *v, void *state, double t, FtcEvent *event,
                              const FtcLog *log) {
    ControllerState *st = (ControllerState *)state;
    const Law *L = &st->law;
    Inputs u;
    if (!inputs_finite(v, t, log)) return FTC_ERROR;
    read_inputs(v, &u);
    st->reached = barrier_latch(L, &u, t, st->reached, log);
    if (L->mode != MODE_PD) return FTC_OK;
    /* k of the next sample: the grid t0 + k h_max, never a running sum */
    while (st->t0 + st->pd_k * L->h_max <= t + 1e-9 * L->h_max) st->pd_k += 1.0;
    if (st->t0 + (st->pd_k - 1.0) * L->h_max >= t - 1e-9 * L->h_max &&
        hold_pd(st, &u, t, log) != FTC_OK)
        return FTC_ERROR;
    event->next_defined = 1;
    event->next_time = st->t0 + st->pd_k * L->h_max;
    return FTC_OK;
}

static const FtcModelExchange model_exchange = {
    N_STATES, N_EVENT_INDICATORS, ME_STATE_ROWS, get_states, set_states, nominals,
    derivatives, indicators, event_update
};

const FtcModel ftc_model = {MODEL_IDENTIFIER_STRING, INSTANTIATION_TOKEN, N_VARS, MODEL_VARS,
                            sizeof(ControllerState), reset, check, initialize, outputs, do_step,
                            &model_exchange};
