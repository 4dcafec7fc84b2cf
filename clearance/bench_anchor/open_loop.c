/* Plain-C reference of the simulator's open loop (actuator + FDD chain), for
 * `clearance bench --anchor`.
 *
 * The same physics and the same structure-of-arrays block layout as the compiled kernel
 * (clearance/simulation/kernel.py in open-loop mode): per step, the turbulence draw and the
 * Dryden filter, the stick of the manoeuvre, the rod command, the OFC, the explicit-midpoint
 * sub-steps of eq. (2), the sensor draw, the LPV gain of eq. (3), the residual generator
 * (eq. 10/11), the Narendra evaluation (eq. 13), the decision (eq. 14) and the recursive DFT
 * bank (eq. 18-20, restart windows, paper or selective rule; the staggered columns of dft_hop
 * start at their offsets, a column names its bin) of the scenarios where it runs.
 * Each phase is a loop over a block of ANCHOR_BLOCK scenarios that the C compiler vectorises;
 * the DFT bank is a masked pass over the block, bin by bin.
 *
 * It reads the kernel's own packed inputs (kernel_driver.kernel_args), so its decisions can
 * be compared with the kernel's (clearance.bench.run_anchor does); transcendental functions
 * come from the C library here, so values agree to round-off, not bit for bit.
 */
#include <math.h>
#include <stdint.h>
#include <string.h>

#define ANCHOR_BLOCK 32
#define ANCHOR_MAX_BINS 128

typedef struct {
    int64_t B, T, M, nmax, nsub, P, selective;
    double ts, ol_gain, sigma, quant;
    /* actuator (eq. 2) */
    double kci, kp, imax, dp, dpref, area, kd, arm, surf, chord, ch0, cha, chd, rod_min,
        rod_max;
    /* residual generator, Narendra filter, decision */
    double e_a, q_s, k_min, k_max, gate, e_g, b_d, alpha, thr;
    const double *psi;     /* 17 Bernoulli-series coefficients of x / (1 - e^-x) */
    const double *sc;      /* (NSC, B) per-scenario floats, rows below */
    const int64_t *si;     /* (NSI, B) per-scenario integers, rows below */
    const double *dryc;    /* (8, B) Dryden coefficients */
    const double *dry0;    /* (3, B) initial Dryden state */
    const double *bp_t, *bp_v; /* (B, P) profile breakpoints */
    const uint64_t *nkey, *wkey;
    const double *w_re, *w_im; /* (M,) bin rotations */
    const int64_t *n_win, *min_count; /* (M,) */
    const double *tab;     /* (8, M) DFT constants (kernel.DFT_TABLE_ROWS) */
    double *fout;          /* (2, B) max theta, max theta in the window */
    int64_t *iout;         /* (4, B) detection step, identification step, bin, divergence */
    double *buf;           /* (B, nmax) scratch: the selective rule's running sums */
} anchor_args;

enum { S_X0, S_V0, S_QBAR, S_ALPHA_T0, S_MAN_START, S_P1, S_P2, S_P3, S_F_AMP, S_F_FREQ,
       S_F_PHASE, S_F_OFFSET, S_F_HOLD, S_G_ONSET, S_G_RATE, S_G_AMP_W, S_C0, S_C1, S_C2,
       NSC };
enum { I_MAN_KIND, I_F_KIND, I_N_F, I_WIN, I_N_STEPS, NSI };
enum { T_THR2, T_SELECTIVE, T_LAG, T_GATE_LO, T_GATE_HI, T_CY_RE, T_CY_IM, T_GATE_QMIN };
/* rows of the staggered windows (dft_hop): windows per N, and each column's start offset */
enum { T_HOP = 19, T_OFFSET = 22 };

static inline uint64_t mix64(uint64_t z)
{
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
    return z ^ (z >> 31);
}

/* counter-based draws: clearance.rng.random_word and normal_pair */
static inline void normal_pair(uint64_t key, uint64_t stream, uint64_t counter, double *c,
                               double *s)
{
    uint64_t w = mix64(key + ((counter * 4ULL + stream) + 1ULL) * 0x9E3779B97F4A7C15ULL);
    double u1 = ((double)(w >> 32) + 0.5) * 2.3283064365386963e-10;
    double u2 = ((double)(w & 0xFFFFFFFFULL) + 0.5) * 2.3283064365386963e-10;
    double rad = sqrt(-2.0 * log(u1));
    *c = rad * cos(6.283185307179586 * u2);
    *s = rad * sin(6.283185307179586 * u2);
}

static inline double dmax(double a, double b) { return a > b ? a : b; }
static inline double dmin(double a, double b) { return a < b ? a : b; }
static inline double clip(double v, double lo, double hi) { return dmin(dmax(v, lo), hi); }
/* finite test on the bits (exponent not all ones), which -ffast-math cannot fold away */
static inline int finite_bits(double v)
{
    uint64_t b;
    memcpy(&b, &v, sizeof b);
    return (b & 0x7FF0000000000000ULL) != 0x7FF0000000000000ULL;
}
static inline double sgn(double v) { return (double)(v > 0.0) - (double)(v < 0.0); }
static inline double ramp(double t, double t0, double inv) { return clip((t - t0) * inv, 0.0, 1.0); }

static inline double rod_speed(const anchor_args *a, double x, double u, double f_res)
{
    double e = u - x;
    double cur = clip(a->kp * e, -a->imax, a->imax);
    double c = a->kci * cur, cm = c * 0.001, inv_area = 1.0 / a->area;
    double num = dmax(a->dp - sgn(e) * f_res * inv_area, 0.0);
    double den = a->dpref + cm * cm * (a->kd * inv_area);
    return c * sqrt(num / den);
}

static inline double resisting(const anchor_args *a, double qb, double at, double x)
{
    double inv_arm = 1.0 / a->arm;
    double delta = x * (0.001 * inv_arm);
    return -(qb * a->surf * a->chord * (a->ch0 + a->cha * at + a->chd * delta)) * inv_arm;
}

static inline double psi(const double *pc, double x)
{
    double x2 = x * x, e = pc[16];
    for (int k = 14; k >= 0; k -= 2) e = e * x2 + pc[k];
    return e + 0.5 * x;
}

#define BLK ANCHOR_BLOCK
#define LANES for (int j = 0; j < BLK; j++)
#define SIMD _Pragma("omp simd")

static void run_block(const anchor_args *a, int64_t i0, int nb)
{
    const int64_t B = a->B, M = a->M, nmax = a->nmax;
    /* per-scenario constants, copied into the block (lanes past nb repeat lane 0) */
    double x0[BLK], inv_v0[BLK], qb[BLK], at0[BLK], t0[BLK], p1[BLK], p2[BLK], ramp_s[BLK],
        inv_ramp[BLK], is_d[BLK], is_pu[BLK], is_po[BLK], f_amp[BLK], f_freq[BLK],
        f_phase[BLK], f_hold[BLK], is_liq[BLK], is_sol[BLK], g_on[BLK], g_rate[BLK],
        g_amp[BLK], lc0[BLK], lc1[BLK], lc2[BLK], dc[8][BLK];
    int64_t nf[BLK], win[BLK], nsteps[BLK], kind[BLK];
    uint64_t nkey[BLK], wkey[BLK];
    /* state */
    double x[BLK], y[BLK], r[BLK], xi[BLK], xu[BLK], x1[BLK], x2[BLK], off[BLK], zs[BLK],
        spare[BLK], zu[BLK], zw[BLK], u[BLK], ue[BLK], at[BLK], xn[BLK], te[BLK], stick[BLK],
        maxt[BLK], maxw[BLK];
    int64_t cur[BLK], nseen[BLK], tdet[BLK], idst[BLK], idbin[BLK], divst[BLK];
    int live[BLK], alarm[BLK], active[BLK];
    static _Thread_local double yre[ANCHOR_MAX_BINS][BLK], yim[ANCHOR_MAX_BINS][BLK],
        sre[ANCHOR_MAX_BINS][BLK], sim[ANCHOR_MAX_BINS][BLK], aux[4][ANCHOR_MAX_BINS][BLK];
    static _Thread_local int64_t cnt[ANCHOR_MAX_BINS][BLK];
    double *buf = a->buf + i0 * nmax;
    const double h = a->ts / (double)a->nsub, sigma = a->sigma, quant = a->quant;
    int any_gust = 0, any_profile = 0;
    for (int j = 0; j < BLK; j++) {
        const int64_t i = i0 + (j < nb ? j : 0);
#define SC(row) a->sc[(row) * B + i]
#define SI(row) a->si[(row) * B + i]
        x0[j] = SC(S_X0);
        inv_v0[j] = 1.0 / SC(S_V0);
        qb[j] = SC(S_QBAR);
        at0[j] = SC(S_ALPHA_T0);
        t0[j] = SC(S_MAN_START);
        p1[j] = SC(S_P1);
        p2[j] = SC(S_P2);
        ramp_s[j] = dmax(SC(S_P3), 1e-3);
        inv_ramp[j] = 1.0 / ramp_s[j];
        kind[j] = SI(I_MAN_KIND);
        is_d[j] = (double)(kind[j] == 1);
        is_pu[j] = (double)(kind[j] == 2);
        is_po[j] = (double)(kind[j] == 3);
        f_amp[j] = SC(S_F_AMP);
        f_freq[j] = SC(S_F_FREQ);
        f_phase[j] = SC(S_F_PHASE) * (0.5 / M_PI);
        f_hold[j] = SC(S_F_HOLD);
        is_liq[j] = (double)(SI(I_F_KIND) == 1);
        is_sol[j] = (double)(SI(I_F_KIND) == 2);
        g_on[j] = SC(S_G_ONSET);
        g_rate[j] = SC(S_G_RATE);
        g_amp[j] = SC(S_G_AMP_W);
        lc0[j] = SC(S_C0);
        lc1[j] = SC(S_C1);
        lc2[j] = SC(S_C2);
        for (int k = 0; k < 8; k++) dc[k][j] = a->dryc[k * B + i];
        nf[j] = SI(I_N_F);
        win[j] = SI(I_WIN);
        nsteps[j] = SI(I_N_STEPS);
        nkey[j] = a->nkey[i];
        wkey[j] = a->wkey[i];
        double c, s;
        normal_pair(nkey[j], 0, 0, &c, &s);
        x[j] = x0[j];
        y[j] = x[j] + sigma * c;
        if (quant > 0.0) y[j] = quant * round(y[j] / quant);
        spare[j] = s;
        r[j] = xi[j] = 0.0;
        xu[j] = a->dry0[0 * B + i];
        x1[j] = a->dry0[1 * B + i];
        x2[j] = a->dry0[2 * B + i];
        off[j] = SC(S_F_OFFSET);
        maxt[j] = 0.0;
        maxw[j] = -INFINITY;
        cur[j] = nseen[j] = 0;
        tdet[j] = idst[j] = idbin[j] = divst[j] = -1;
        live[j] = j < nb;
        alarm[j] = active[j] = 0;
        any_gust |= g_amp[j] != 0.0;
        any_profile |= kind[j] == 7;
#undef SC
#undef SI
    }
    for (int64_t m = 0; m < M; m++)
        LANES {
            yre[m][j] = yim[m][j] = sim[m][j] = 0.0;
            sre[m][j] = 1.0;
            cnt[m][j] = -(int64_t)a->tab[T_OFFSET * M + m]; /* a staggered column starts later */
            aux[0][m][j] = aux[1][m][j] = aux[2][m][j] = aux[3][m][j] = 0.0;
        }
    int n_live = nb;
    for (int64_t n = 0; n < a->T && n_live > 0; n++) {
        const double t = (double)n * a->ts;
        SIMD LANES normal_pair(wkey[j], 1, (uint64_t)n, &zu[j], &zw[j]);
        SIMD LANES {
            /* Dryden filters (the longitudinal one only moves the recorded u_g here) */
            double xu_n = dc[0][j] * xu[j] + dc[1][j] * zu[j];
            double x1_n = dc[2][j] * x1[j] + dc[4][j] * zw[j];
            double x2_n = dc[3][j] * x1[j] + dc[2][j] * x2[j] + dc[5][j] * zw[j];
            xu[j] = xu_n;
            x1[j] = x1_n;
            x2[j] = x2_n;
            at[j] = dc[6][j] * x1_n + dc[7][j] * x2_n;
        }
        if (any_gust)
            SIMD LANES {
                double c = (t - g_on[j]) * g_rate[j];
                double in = (double)(c >= 0.0) * (double)(c <= 1.0);
                at[j] += in * (0.5 * g_amp[j]) * (1.0 - cos(6.283185307179586 * clip(c, 0.0, 1.0)));
            }
        SIMD LANES {
            at[j] = at0[j] + at[j] * inv_v0[j];
            double first = (double)(t >= t0[j]) * (double)(t < t0[j] + p2[j]);
            double second = (double)(t >= t0[j] + p2[j]) * (double)(t < t0[j] + 2.0 * p2[j]);
            double trap = p1[j] * (ramp(t, t0[j], inv_ramp[j])
                                   - ramp(t, t0[j] + ramp_s[j] + p2[j], inv_ramp[j]));
            stick[j] = is_d[j] * p1[j] * (first - second) + (is_pu[j] - is_po[j]) * trap;
        }
        if (any_profile)
            for (int j = 0; j < nb; j++) {
                if (kind[j] != 7) continue;
                const double *bt = a->bp_t + (i0 + j) * a->P, *bv = a->bp_v + (i0 + j) * a->P;
                double tr = t - t0[j];
                int64_t c = cur[j];
                while (c < a->P - 2 && tr >= bt[c + 1]) c++;
                cur[j] = c;
                double v = tr <= bt[c] ? bv[c] : tr >= bt[c + 1] ? bv[c + 1]
                           : bv[c] + (bv[c + 1] - bv[c]) * ((tr - bt[c]) / (bt[c + 1] - bt[c]));
                stick[j] += v;
            }
        SIMD LANES {
            u[j] = clip(x0[j] + a->ol_gain * stick[j], a->rod_min, a->rod_max);
            double act = (double)(n >= nf[j]);
            double first = (double)(n == nf[j]) * is_sol[j] * (double)(f_hold[j] > 0.0);
            off[j] += first * (u[j] - off[j]);
            double cyc = f_freq[j] * ((double)(n - nf[j]) * a->ts) + f_phase[j];
            double sv = f_amp[j] * sin(6.283185307179586 * (cyc - floor(cyc)));
            double f = act > 0.0 ? sv : 0.0;
            ue[j] = u[j] + is_liq[j] * f + is_sol[j] * act * (off[j] + f - u[j]);
            xn[j] = x[j];
        }
        for (int64_t k = 0; k < a->nsub; k++)
            SIMD LANES {
                double v1 = rod_speed(a, xn[j], ue[j], resisting(a, qb[j], at[j], xn[j]));
                double xm = xn[j] + 0.5 * h * v1;
                double v2 = rod_speed(a, xm, ue[j], resisting(a, qb[j], at[j], xm));
                xn[j] = clip(xn[j] + h * v2, a->rod_min, a->rod_max);
            }
        if ((n + 1) % 2 == 0) {
            SIMD LANES normal_pair(nkey[j], 0, (uint64_t)((n + 1) / 2), &zs[j], &spare[j]);
        } else {
            LANES zs[j] = spare[j];
        }
        SIMD LANES {
            double yn = xn[j] + sigma * zs[j];
            if (quant > 0.0) yn = quant * round(yn / quant);
            double kl = lc0[j] + lc1[j] * sgn(u[j] - y[j]) * (y[j] + lc2[j]);
            double kc = clip(kl, a->k_min, a->k_max);
            double e = y[j] - u[j];
            double w = (double)(fabs(e) < a->gate);
            double rn = a->e_a * r[j] + w * a->q_s * (kc * e + (psi(a->psi, kc * a->ts) / a->ts) * (yn - y[j]));
            xi[j] = a->e_g * xi[j] + a->b_d * fabs(r[j]);
            r[j] = rn;
            te[j] = xi[j] + a->alpha * fabs(rn);
            x[j] = xn[j];
            y[j] = yn;
        }
        const int64_t m1 = n + 1;
        n_live = 0;
        int n_act = 0;
        SIMD LANES {
            int lv = live[j] & (m1 <= nsteps[j]);
            int ok = finite_bits(x[j] + r[j] + xi[j]);
            divst[j] = (lv & !ok) ? m1 : divst[j];
            lv = lv & ok;
            live[j] = lv;
            maxt[j] = lv ? dmax(maxt[j], te[j]) : maxt[j];
            int inwin = lv & (m1 >= nf[j]) & (m1 <= nf[j] + win[j]);
            maxw[j] = inwin ? dmax(maxw[j], te[j]) : maxw[j];
            int fire = lv & (te[j] >= a->thr);
            int first = fire & !alarm[j];
            tdet[j] = first ? m1 : tdet[j];
            alarm[j] |= fire;
            active[j] = (active[j] | first) & lv;
        }
        LANES {
            n_live += live[j];
            n_act += active[j];
        }
        if (n_act == 0) continue;
        /* the DFT bank: a masked pass over the block, bin by bin (eq. 18, 20) */
        double c0[BLK], best[BLK];
        int64_t bestm[BLK];
        const int64_t hop = a->selective ? (int64_t)a->tab[T_HOP * M] : 1;
        LANES {
            int64_t ns = nseen[j];
            double cp = ns > 0 ? buf[j * nmax + (ns - 1) % nmax] : 0.0;
            c0[j] = cp + r[j];
            best[j] = 0.0;
            bestm[j] = -1;
        }
        for (int64_t m = 0; m < M; m++) {
            const double wr = a->w_re[m], wi = a->w_im[m], thr2 = a->tab[T_THR2 * M + m];
            const int64_t N = a->n_win[m], lag = (int64_t)a->tab[T_LAG * M + m];
            for (int j = 0; j < nb; j++) {
                if (!active[j]) continue;
                const double rr = r[j];
                double yr = yre[m][j], yi = yim[m][j], sr = sre[m][j], sg = sim[m][j];
                int64_t c = cnt[m][j];
                if (c < 0) { cnt[m][j] = c + 1; continue; } /* before its first window */
                int restart = c >= N;
                if (restart) { yr = yi = sg = 0.0; sr = 1.0; c = 0; }
                yr += rr * sr;
                yi += rr * sg;
                c += 1;
                yre[m][j] = yr;
                yim[m][j] = yi;
                sre[m][j] = sr * wr - sg * wi;
                sim[m][j] = sr * wi + sg * wr;
                cnt[m][j] = c;
                double ratio = 0.0;
                if (a->selective) {
                    double pp = aux[0][m][j], qq = aux[1][m][j], sm = aux[2][m][j], nt = aux[3][m][j];
                    if (restart) pp = qq = sm = nt = 0.0;
                    const int64_t ns = nseen[j];
                    if (ns >= 5 * lag) {
                        const double *bj = buf + j * nmax;
                        double b1 = bj[(ns - lag) % nmax], b2 = bj[(ns - 2 * lag) % nmax],
                               b3 = bj[(ns - 3 * lag) % nmax], b4 = bj[(ns - 4 * lag) % nmax],
                               b5 = bj[(ns - 5 * lag) % nmax];
                        double e0 = ((c0[j] - 3.0 * b1) + 3.0 * b2) - b3;
                        double e1 = ((b1 - 3.0 * b2) + 3.0 * b3) - b4;
                        double e2 = ((b2 - 3.0 * b3) + 3.0 * b4) - b5;
                        pp += e1 * (e0 + e2);
                        qq += e1 * e1;
                        nt += 1.0;
                    }
                    sm += rr;
                    aux[0][m][j] = pp;
                    aux[1][m][j] = qq;
                    aux[2][m][j] = sm;
                    aux[3][m][j] = nt;
                    if (c >= N && qq > a->tab[T_GATE_QMIN * M + m] * nt && nt > 0.0
                        && pp >= a->tab[T_GATE_HI * M + m] * qq && pp <= a->tab[T_GATE_LO * M + m] * qq) {
                        double mean = sm / (double)N;
                        double pr = yr - mean * a->tab[T_CY_RE * M + m];
                        double pi_ = yi - mean * a->tab[T_CY_IM * M + m];
                        ratio = (pr * pr + pi_ * pi_) / thr2;
                    }
                } else if (c >= a->min_count[m]) {
                    ratio = (yr * yr + yi * yi) / thr2;
                }
                if (ratio > 1.0 && ratio > best[j]) { best[j] = ratio; bestm[j] = m; }
            }
        }
        for (int j = 0; j < nb; j++) {
            if (!active[j]) continue;
            if (a->selective) buf[j * nmax + nseen[j] % nmax] = c0[j];
            nseen[j] += 1;
            if (bestm[j] >= 0) {
                active[j] = 0;
                idst[j] = m1;
                idbin[j] = bestm[j] / hop; /* the bin of the column */
            }
        }
    }
    for (int j = 0; j < nb; j++) {
        a->fout[0 * B + i0 + j] = maxt[j];
        a->fout[1 * B + i0 + j] = maxw[j];
        a->iout[0 * B + i0 + j] = tdet[j];
        a->iout[1 * B + i0 + j] = idst[j];
        a->iout[2 * B + i0 + j] = idbin[j];
        a->iout[3 * B + i0 + j] = divst[j];
    }
}

/* Blocks b0 .. b1-1 of ANCHOR_BLOCK scenarios; returns 0, or -1 if M exceeds the bins. */
int anchor_run_blocks(const anchor_args *a, int64_t b0, int64_t b1)
{
    if (a->M > ANCHOR_MAX_BINS) return -1;
    for (int64_t bk = b0; bk < b1; bk++) {
        int64_t i0 = bk * ANCHOR_BLOCK;
        int64_t nb = a->B - i0 < ANCHOR_BLOCK ? a->B - i0 : ANCHOR_BLOCK;
        run_block(a, i0, (int)nb);
    }
    return 0;
}

int anchor_block_size(void) { return ANCHOR_BLOCK; }
