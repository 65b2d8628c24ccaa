/* The Chapter-4 robot's onboard loop for one tick, compiled: the same arithmetic as the
 * Python functions it replaces, operation for operation, so that a run gives the same
 * bits with either (tests/test_onboard.py compares them).
 *
 *   guidance (4.3)-(4.6)   fleet/control/simulator.py, potentials.py
 *   outer loop (4.7),(4.9) fleet/control/kanayama.py
 *   simulator (4.2)        fleet/control/unicycle.py arc
 *   L1 inner loop (4.12)-(4.14)  fleet/control/l1.py L1Channel.step (or a baseline:
 *                          fleet/control/baselines.py Proportional, PI)
 *   plant (4.1)            fleet/sim/plant.py Plant.step / Plant.track
 *   odometry               fleet/sim/estimation.py propagate
 *
 * One call runs `substeps` onboard steps from the state buffer, in place. Parameters,
 * state and the odometry records are flat arrays of doubles whose field order is PARAMS,
 * STATE and ODO (exported as tuples of names: fleet/nodes/onboard.py packs the parameters
 * by name and checks the state's and the records' layout against its own).
 *
 * Built with -ffp-contract=off (no fused multiply-adds) and without the sin/cos builtins
 * (no sincos merging): each operation rounds as CPython's float does, and sin, cos, atan2,
 * log, exp and fmod are the C library's, as CPython's math module calls them. hypot is
 * not: math.hypot is CPython's own correctly rounded sum of squares, re-derived below.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <float.h>
#include <math.h>

#define FIELDS_PARAMS(X) \
    X(cascade) X(inner_kind) X(kalman) X(h) X(substeps) X(guidance_every) \
    X(k_v) X(k_omega) X(k_1) X(k_2) X(r_c) X(r_d) X(r_i) X(pot_h) X(R_c) X(R_d) \
    X(speed_min) X(speed_max) X(turn_max) X(stop_margin) \
    X(k_x) X(k_y) X(k_theta) \
    X(lv_p00) X(lv_p01) X(lv_p10) X(lv_p11) X(lv_g00) X(lv_g01) X(lv_g10) X(lv_g11) X(lv_decay) X(lv_bound) \
    X(lw_p00) X(lw_p01) X(lw_p10) X(lw_p11) X(lw_g00) X(lw_g01) X(lw_g10) X(lw_g11) X(lw_decay) X(lw_bound) \
    X(cv_a) X(cv_b) X(cv_limit) X(cv_gain) X(cv_offset) X(cv_freq) X(cv_phase) X(cv_lag) X(cv_change_at) X(cv_factor) \
    X(cv_alpha) X(cv_rest) X(cv_ah) \
    X(cw_a) X(cw_b) X(cw_limit) X(cw_gain) X(cw_offset) X(cw_freq) X(cw_phase) X(cw_lag) X(cw_change_at) X(cw_factor) \
    X(cw_alpha) X(cw_rest) X(cw_ah) \
    X(odo_speed_scale) X(odo_turn_scale) X(odo_turn_bias) \
    X(q_dist) X(q_turn) X(q_drift) X(q_walk_pos) X(q_walk_th)

#define FIELDS_STATE(X) \
    X(t0) X(tg_x) X(tg_y) X(tg_vx) X(tg_vy) X(tg_t) X(tg_speed) X(tg_heading) \
    X(sx) X(sy) X(sth) X(v_s) X(w_s) X(v_c) X(w_c) X(u_v) X(u_w) \
    X(x) X(y) X(theta) X(v) X(w) X(ua_v) X(ua_w) \
    X(lv_vhat) X(lv_sigma) X(lv_u) X(lv_v) X(lw_vhat) X(lw_sigma) X(lw_u) X(lw_v) \
    X(e_t) X(e_x) X(e_y) X(e_th) X(e_ox) X(e_oy) X(e_oth) X(e_cx) X(e_cy) X(e_cth) X(e_cc) X(e_cs) \
    X(p_xx) X(p_xy) X(p_xt) X(p_yy) X(p_yt) X(p_tt)

#define FIELDS_ODO(X) X(t) X(x) X(y) X(th) X(v) X(w) X(h)

#define ENUM_P(name) P_##name,
#define ENUM_S(name) S_##name,
enum params { FIELDS_PARAMS(ENUM_P) P_LEN };
enum state { FIELDS_STATE(ENUM_S) S_LEN };
#define ENUM_ODO(name) O_##name,
enum odo { FIELDS_ODO(ENUM_ODO) O_LEN };
#define NAME(name) #name,
static const char *param_names[] = {FIELDS_PARAMS(NAME)};
static const char *state_names[] = {FIELDS_STATE(NAME)};
static const char *odo_names[] = {FIELDS_ODO(NAME)};

/* Python's min(max(v, lo), hi): max(a, b) keeps a unless b > a, min(a, b) keeps a unless b < a */
static inline double clip(double v, double lo, double hi) {
    double m = lo > v ? lo : v;
    return hi < m ? hi : m;
}

static const double TWO_PI = 2.0 * 3.141592653589793;

static inline double wrap(double a) { /* unicycle.wrap */
    a = fmod(a + 3.141592653589793, TWO_PI);
    if (a <= 0.0) a += TWO_PI;
    return a - 3.141592653589793;
}

/* ---- math.hypot of two numbers, as CPython rounds it: scale by a power of two so the larger
 * lies in [0.5, 1), add the squares exactly (each square split into its rounded value and the
 * rounding error, the running sum kept with its error, started from 1 so that every addend is
 * smaller than the sum), take the root and correct it once by Newton's step on the residual. */
typedef struct { double hi, lo; } two;

static inline two exact_sum(double big, double small) { /* |big| >= |small| */
    double s = big + small;
    return (two){s, (big - s) + small};
}

static inline two exact_product(double a, double b) { /* Veltkamp split, Dekker product */
    double ta = a * 134217729.0, tb = b * 134217729.0;
    double ah = ta - (ta - a), al = a - ah;
    double bh = tb - (tb - b), bl = b - bh;
    double p = ah * bh, q = ah * bl + al * bh;
    double z = p + q;
    return (two){z, p - z + q + al * bl};
}

static double norm2(double a, double b, double big) {
    int e;
    if (big == 0.0) return big;
    frexp(big, &e);
    if (e < -1023) return DBL_MIN * norm2(a / DBL_MIN, b / DBL_MIN, big / DBL_MIN);
    double scale = ldexp(1.0, -e), sum = 1.0, err_sq = 0.0, err_add = 0.0, r, corr;
    double comps[2] = {a * scale, b * scale};
    for (int i = 0; i < 2; i++) {
        two sq = exact_product(comps[i], comps[i]);
        two s = exact_sum(sum, sq.hi);
        sum = s.hi;
        err_sq += sq.lo;
        err_add += s.lo;
    }
    r = sqrt(sum - 1.0 + (err_sq + err_add));
    two sq = exact_product(-r, r);
    two s = exact_sum(sum, sq.hi);
    sum = s.hi;
    err_sq += sq.lo;
    err_add += s.lo;
    corr = sum - 1.0 + (err_sq + err_add);
    r += corr / (2.0 * r);
    return r / scale;
}

static double py_hypot(double x, double y) {
    double a = fabs(x), b = fabs(y), big = 0.0;
    if (a > big) big = a;
    if (b > big) big = b;
    if (isinf(a) || isinf(b)) return INFINITY;
    if (isnan(x) || isnan(y)) return NAN;
    return norm2(a, b, big);
}

/* ---- unicycle.arc (4.2) */
static inline void arc(double x, double y, double th, double v, double w, double h, double *o) {
    double dth = w * h;
    if (fabs(dth) < 1e-9) {
        double c = v * h * (1.0 - dth * dth / 6.0);
        double mid = th + 0.5 * dth;
        o[0] = x + c * cos(mid);
        o[1] = y + c * sin(mid);
        o[2] = th + dth;
        return;
    }
    double r = v / w, th2 = th + dth;
    o[0] = x + r * (sin(th2) - sin(th));
    o[1] = y - r * (cos(th2) - cos(th));
    o[2] = th2;
}

/* ---- potentials (4.4)-(4.6): the slopes only */
static inline double barrier_slope(double z, double z_c, double z_d) {
    if (z <= z_c) return -INFINITY;
    double e = z - z_c, w = z_d - z_c;
    return 1.0 / e - w / (e * e);
}

static inline double inter_agent_slope(double z, double r_c, double r_d, double r_i, double h) {
    if (z < r_d) return barrier_slope(z, r_c, r_d);
    if (z < r_i) {
        double w = r_i - r_d;
        double phase = 3.141592653589793 * (z - 0.5 * (r_i + r_d)) / w;
        return 0.5 * h * 3.141592653589793 / w * cos(phase);
    }
    return 0.0;
}

static inline double target_slope(double z, double R_c, double R_d) {
    if (z < R_d) return barrier_slope(z, R_c, R_d);
    return log(z - R_d + 1.0);
}

static inline int heading_into(double x, double y, double c, double s, double nx, double ny, double r2) {
    double dx = nx - x, dy = ny - y;
    return dx * dx + dy * dy < r2 && dx * c + dy * s > 0.0;
}

/* simulator.guidance (4.3) with its neighbours and the target extrapolated to t */
static void guide(const double *P, double *S, const double *nb, Py_ssize_t n, double t) {
    double x, y, th;
    if (P[P_cascade] != 0.0) {
        x = S[S_sx], y = S[S_sy], th = S[S_sth];
    } else {
        x = S[S_e_x], y = S[S_e_y], th = S[S_e_th];
    }
    double tx = S[S_tg_x] + S[S_tg_vx] * (t - S[S_tg_t]), ty = S[S_tg_y] + S[S_tg_vy] * (t - S[S_tg_t]);
    double speed = S[S_tg_speed], heading = S[S_tg_heading];
    double gx = 0.0, gy = 0.0, dx, dy, d, sl;
    for (Py_ssize_t i = 0; i < n; i++) {
        const double *q = nb + 5 * i;
        dx = x - (q[0] + q[2] * (t - q[4]));
        dy = y - (q[1] + q[3] * (t - q[4]));
        d = py_hypot(dx, dy);
        if (d >= P[P_r_i] || d == 0.0) continue;
        sl = inter_agent_slope(d, P[P_r_c], P[P_r_d], P[P_r_i], P[P_pot_h]);
        sl = -1e6 > sl ? -1e6 : sl;
        gx += sl * dx / d;
        gy += sl * dy / d;
    }
    dx = x - tx;
    dy = y - ty;
    d = py_hypot(dx, dy);
    if (d > 0.0) {
        sl = target_slope(d, P[P_R_c], P[P_R_d]);
        sl = -1e6 > sl ? -1e6 : sl;
        gx += sl * dx / d;
        gy += sl * dy / d;
    }
    double c = cos(th), s = sin(th);
    double vs = speed - P[P_k_v] * (gx * c + gy * s);
    double vdx = -P[P_k_1] * gx + P[P_k_2] * speed * cos(heading);
    double vdy = -P[P_k_1] * gy + P[P_k_2] * speed * sin(heading);
    double th_d = (vdx != 0.0 || vdy != 0.0) ? atan2(vdy, vdx) : th;
    double ws = -P[P_k_omega] * wrap(th - th_d);
    vs = clip(vs, P[P_speed_min], P[P_speed_max]);
    ws = clip(ws, -P[P_turn_max], P[P_turn_max]);
    double rn = P[P_r_c] + P[P_stop_margin], rn2 = rn * rn;
    int stop = 0;
    for (Py_ssize_t i = 0; i < n && !stop; i++) {
        const double *q = nb + 5 * i;
        stop = heading_into(x, y, c, s, q[0] + q[2] * (t - q[4]), q[1] + q[3] * (t - q[4]), rn2);
    }
    if (!stop) {
        double rt = P[P_R_c] + P[P_stop_margin];
        stop = heading_into(x, y, c, s, tx, ty, rt * rt);
    }
    if (stop) vs = 0.0;
    S[S_v_s] = vs;
    S[S_w_s] = ws;
}

/* ---- L1Channel.step (4.12)-(4.14); l: the channel's 10 parameters, st: its 4 states */
static inline double l1_step(const double *l, double *st, double v, double vc) {
    double vm = 0.5 * (st[3] + v);
    double vh = l[0] * st[0] + l[1] * st[1] + l[4] * st[2] + l[5] * vm;
    double sig = l[2] * st[0] + l[3] * st[1] + l[6] * st[2] + l[7] * vm;
    sig = clip(sig, -l[9], l[9]);
    double u = l[8] * st[2] + (1.0 - l[8]) * (vc - sig);
    st[0] = vh, st[1] = sig, st[2] = u, st[3] = v;
    return u;
}

/* ---- the inner loop of one channel: kind 1 L1 (l: its 10 parameters, st: its 4 states),
 * 2 baselines.Proportional (l[0] = k), 3 baselines.PI (l = k_p, k_i, h; st[0] the integral) */
enum { INNER_IDEAL, INNER_L1, INNER_PROPORTIONAL, INNER_PI };

static inline double inner_step(int kind, const double *l, double *st, double v, double vc) {
    if (kind == INNER_L1) return l1_step(l, st, v, vc);
    if (kind == INNER_PROPORTIONAL) return l[0] * (vc - v);
    double e = vc - v, u = l[0] * e + l[1] * st[0];
    st[0] = st[0] + e * l[2];
    return u;
}

/* ---- plant.Channel.actuate and .step (4.1); c: the channel's 13 parameters */
static inline void actuate(const double *c, double h, double ua, double u, double *next, double *mean) {
    double alpha = exp(-h / c[7]);
    *next = u + (ua - u) * alpha;
    *mean = u + (ua - u) * (1.0 - alpha) * c[7] / h;
}

static inline double disturbance(const double *c, double t, double x) {
    double ph = c[5] * t + c[6];
    return c[3] * sin(ph) * x + c[4] * cos(ph);
}

static inline void channel_step(const double *c, double h, double x, double u, double t, double *next, double *mean) {
    double a = c[0], b = t >= c[8] ? c[1] * c[9] : c[1];
    double f = u + disturbance(c, t, x), nx, mn;
    if (c[3] != 0.0 || c[5] != 0.0) f = u + disturbance(c, t + 0.5 * h, x + 0.5 * h * (b * f - a * x));
    if (a * h < 1e-12) {
        nx = x + b * f * h;
        mn = x + 0.5 * b * f * h;
    } else {
        double ss = b / a * f;
        nx = ss + (x - ss) * c[10];
        mn = ss + (x - ss) * c[11] / c[12];
    }
    *next = clip(nx, -c[2], c[2]);
    *mean = clip(mn, -c[2], c[2]);
}

/* ---- one onboard step (RobotNode._step) */
static void step(const double *P, double *S, double t, double *odo) {
    double h = P[P_h], vs = S[S_v_s], ws = S[S_w_s], vc, wc, o[3];
    if (P[P_cascade] != 0.0) {
        double xs = S[S_sx], ys = S[S_sy], ths = S[S_sth];
        double c = cos(S[S_e_th]), s = sin(S[S_e_th]), dx = xs - S[S_e_x], dy = ys - S[S_e_y]; /* (4.7) */
        double xe = c * dx + s * dy, ye = -s * dx + c * dy, the = wrap(ths - S[S_e_th]);
        vc = P[P_k_x] * xe + vs * cos(the); /* (4.9) */
        wc = ws + vs * (P[P_k_y] * ye + P[P_k_theta] * sin(the));
        arc(xs, ys, ths, vs, ws, h, o); /* (4.2) */
        S[S_sx] = o[0], S[S_sy] = o[1], S[S_sth] = o[2];
    } else {
        vc = vs, wc = ws;
    }
    S[S_v_c] = vc, S[S_w_c] = wc;
    const double *cv = P + P_cv_a, *cw = P + P_cw_a;
    double v0 = S[S_v], w0 = S[S_w];
    int kind = (int)P[P_inner_kind];
    if (kind == INNER_IDEAL) { /* Plant.track */
        double vv = clip(vc, -cv[2], cv[2]), ww = clip(wc, -cw[2], cw[2]);
        arc(S[S_x], S[S_y], S[S_theta], vv, ww, h, o);
        S[S_x] = o[0], S[S_y] = o[1], S[S_theta] = o[2], S[S_v] = vv, S[S_w] = ww, S[S_ua_v] = 0.0, S[S_ua_w] = 0.0;
        S[S_u_v] = vc, S[S_u_w] = wc;
    } else { /* L1 (4.12)-(4.14) or a baseline, then Plant.step (4.1) */
        double uv = inner_step(kind, P + P_lv_p00, S + S_lv_vhat, v0, vc);
        double uw = inner_step(kind, P + P_lw_p00, S + S_lw_vhat, w0, wc);
        S[S_u_v] = uv, S[S_u_w] = uw;
        double nav = uv, mav = uv, naw = uw, maw = uw, v1, vm, w1, wm;
        if (cv[7] > 0.0) actuate(cv, h, S[S_ua_v], uv, &nav, &mav);
        if (cw[7] > 0.0) actuate(cw, h, S[S_ua_w], uw, &naw, &maw);
        channel_step(cv, h, v0, mav, t, &v1, &vm);
        channel_step(cw, h, w0, maw, t, &w1, &wm);
        arc(S[S_x], S[S_y], S[S_theta], vm, wm, h, o);
        S[S_x] = o[0], S[S_y] = o[1], S[S_theta] = o[2], S[S_v] = v1, S[S_w] = w1, S[S_ua_v] = nav, S[S_ua_w] = naw;
    }
    /* odometry over the step, trapezoidal: estimation.propagate */
    double om = 0.5 * (v0 + S[S_v]) * P[P_odo_speed_scale];
    double wm_ = 0.5 * (w0 + S[S_w]) * P[P_odo_turn_scale] + P[P_odo_turn_bias];
    odo[O_t] = S[S_e_t], odo[O_x] = S[S_e_ox], odo[O_y] = S[S_e_oy], odo[O_th] = S[S_e_oth];
    odo[O_v] = om, odo[O_w] = wm_, odo[O_h] = h;
    arc(S[S_e_ox], S[S_e_oy], S[S_e_oth], om, wm_, h, o);
    double cc = S[S_e_cc], cs = S[S_e_cs];
    double ex = S[S_e_cx] + cc * o[0] - cs * o[1];
    double ey = S[S_e_cy] + cs * o[0] + cc * o[1];
    if (P[P_kalman] != 0.0) {
        double a = S[S_e_y] - ey, b = ex - S[S_e_x];
        double pxx = S[S_p_xx], pxy = S[S_p_xy], pxt = S[S_p_xt], pyy = S[S_p_yy], pyt = S[S_p_yt], ptt = S[S_p_tt];
        double ds = fabs(om) * h;
        double qp = P[P_q_dist] * ds + P[P_q_walk_pos] * h;
        double qt = P[P_q_turn] * fabs(wm_) * h + P[P_q_drift] * ds + P[P_q_walk_th] * h;
        S[S_p_xx] = pxx + 2 * a * pxt + a * a * ptt + qp;
        S[S_p_xy] = pxy + a * pyt + b * pxt + a * b * ptt;
        S[S_p_xt] = pxt + a * ptt;
        S[S_p_yy] = pyy + 2 * b * pyt + b * b * ptt + qp;
        S[S_p_yt] = pyt + b * ptt;
        S[S_p_tt] = ptt + qt;
    }
    S[S_e_t] = S[S_e_t] + h;
    S[S_e_x] = ex, S[S_e_y] = ey, S[S_e_th] = S[S_e_cth] + o[2];
    S[S_e_ox] = o[0], S[S_e_oy] = o[1], S[S_e_oth] = o[2];
    if (P[P_cascade] == 0.0) S[S_sx] = S[S_e_x], S[S_sy] = S[S_e_y], S[S_sth] = S[S_e_th];
}

static int buffer(PyObject *obj, Py_buffer *view, int writable, Py_ssize_t n, const char *what) {
    if (PyObject_GetBuffer(obj, view, writable ? PyBUF_WRITABLE | PyBUF_FORMAT : PyBUF_FORMAT) < 0) return -1;
    if (view->itemsize != sizeof(double) || view->format == NULL || strcmp(view->format, "d") != 0 ||
        (n >= 0 && view->len != n * (Py_ssize_t)sizeof(double))) {
        PyErr_Format(PyExc_ValueError, "%s: expected %zd doubles", what, n);
        PyBuffer_Release(view);
        return -1;
    }
    return 0;
}

static PyObject *tick(PyObject *self, PyObject *args) {
    PyObject *po, *so, *no, *oo;
    Py_buffer pb, sb, nb, ob;
    if (!PyArg_ParseTuple(args, "OOOO:tick", &po, &so, &no, &oo)) return NULL;
    if (buffer(po, &pb, 0, P_LEN, "params") < 0) return NULL;
    if (buffer(so, &sb, 1, S_LEN, "state") < 0) goto fail_p;
    if (buffer(no, &nb, 0, -1, "neighbours") < 0) goto fail_s;
    const double *P = pb.buf;
    Py_ssize_t steps = (Py_ssize_t)P[P_substeps], every = (Py_ssize_t)P[P_guidance_every];
    if (steps < 1 || every < 1 || nb.len % (5 * sizeof(double)) != 0 || P[P_inner_kind] < INNER_IDEAL ||
        P[P_inner_kind] > INNER_PI) {
        PyErr_SetString(PyExc_ValueError, "substeps and guidance_every >= 1, an inner loop kind 0-3, neighbours 5 doubles each");
        goto fail_n;
    }
    if (buffer(oo, &ob, 1, steps * O_LEN, "odometry") < 0) goto fail_n;
    double *S = sb.buf, *odo = ob.buf;
    Py_ssize_t n = nb.len / (5 * (Py_ssize_t)sizeof(double));
    double t0_ = S[S_t0];
    for (Py_ssize_t j = 0; j < steps; j++) {
        double t = t0_ + (double)j * P[P_h];
        if (j % every == 0) guide(P, S, nb.buf, n, t);
        step(P, S, t, odo + O_LEN * j);
    }
    PyBuffer_Release(&ob);
    PyBuffer_Release(&nb);
    PyBuffer_Release(&sb);
    PyBuffer_Release(&pb);
    Py_RETURN_NONE;
fail_n:
    PyBuffer_Release(&nb);
fail_s:
    PyBuffer_Release(&sb);
fail_p:
    PyBuffer_Release(&pb);
    return NULL;
}

static PyObject *hypot_(PyObject *self, PyObject *args) {
    double x, y;
    if (!PyArg_ParseTuple(args, "dd:hypot", &x, &y)) return NULL;
    return PyFloat_FromDouble(py_hypot(x, y));
}

static PyObject *names(const char **list, Py_ssize_t n) {
    PyObject *t = PyTuple_New(n);
    if (t == NULL) return NULL;
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *s = PyUnicode_FromString(list[i]);
        if (s == NULL) {
            Py_DECREF(t);
            return NULL;
        }
        PyTuple_SET_ITEM(t, i, s);
    }
    return t;
}

static PyMethodDef methods[] = {
    {"tick", tick, METH_VARARGS,
     "tick(params, state, neighbours, odometry): run one tick's onboard steps on `state` in place,\n"
     "writing each step's odometry record into `odometry` (arrays of doubles; see PARAMS, STATE, ODO)."},
    {"hypot", hypot_, METH_VARARGS, "hypot(x, y): the kernel's sqrt(x*x + y*y), rounded as math.hypot."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_onboard", "The robot's onboard loop, compiled.", -1, methods};

PyMODINIT_FUNC PyInit__onboard(void) {
    PyObject *mod = PyModule_Create(&module);
    if (mod == NULL) return NULL;
    if (PyModule_AddObject(mod, "PARAMS", names(param_names, P_LEN)) < 0 ||
        PyModule_AddObject(mod, "STATE", names(state_names, S_LEN)) < 0 ||
        PyModule_AddObject(mod, "ODO", names(odo_names, O_LEN)) < 0) {
        Py_DECREF(mod);
        return NULL;
    }
    return mod;
}
