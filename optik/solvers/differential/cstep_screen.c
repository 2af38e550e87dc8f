/* The collision screen of the compiled DiffIK step (optik.CollisionLimit, issue 22).
 *
 * Precedes cstep.c in the translation unit when the DiffIK has CollisionLimits; cstep.py
 * writes, per limit j, the robot's data (cs_col_fixed_t CS_COL[j]: the links' capsules in
 * their frames, a bounding ball per link, the self pairs) and CS_NCOL, CS_COL_MAXL,
 * CS_COL_MAXC, CS_COL_MAXO (the obstacle slots). The obstacles -- per slot its pose, size
 * and kind, the obstacle pairs, what the rows take -- come at run time in the limit's
 * parameters (cs_col_scene): one library serves every scene of the robot. The step's task
 * function then also returns, per limit, the poses of its collision frames (12 numbers
 * each: R row-major, then t), from the FK the tasks compute anyway.
 *
 * cs_col_screen decides per limit whether some pair is within its influence distance: a
 * pair whose links' bounding balls (or a link's ball and the obstacle: a plane, a ball about
 * it, a box's exact distance to the ball's centre less the box bound's slack) are farther
 * apart than the influence costs a few flops, and so does each pair of capsules whose balls
 * are; the others get the screen's own bound -- the same
 * formulas as optik.collision.proximity (the distance of two capsules' segments, of a
 * capsule to a plane, a ball, a capsule, a box through the tangent lines at the ends of
 * BOX_PIECES pieces) -- until one is below the influence. No pair near: the step is the
 * step without the limit. */
#include <math.h>
#include <stdlib.h>
#include <string.h>

/* What cstep.py writes of limit j: the robot's part (CS_COL[j]). The scene's part -- the
   obstacles' kinds, their pairs, what the rows take -- is a table in the limit's obstacle
   parameters p (after the slots' poses and sizes: Proximity.screen_parameters), so that one
   compiled step serves every scene of at most `slots` objects. */
typedef struct {
  int nl, nself, slots, nf;
  int fout;                /* offset of the frames' poses in the tasks' outputs (k->e) */
  int pin;                 /* index of the obstacles' parameters among the tasks' inputs */
  int head;                /* index in p of the table's stamp (CS_COL_OBST slots before it),
                              then of its number of objects, obstacle pairs, capsule pairs
                              and whether some pair is not taken (the rows: inexact) */
  int o_kind, o_pair, o_take, o_cp; /* the table's parts in p: per slot its kind; per
                              obstacle pair (link, object); per body pair whether the rows
                              take it; per capsule pair its body pair, ends, row */
  const int* lf;           /* (nl,) collision frame of each link */
  const casadi_real* ball; /* (nl, 6) a ball containing each link's capsules (frame: centre,
                              radius), its longest segment / CS_COL_PIECES, and the largest
                              norm of its capsules' ends (frame coordinates) */
  const int* lcap;         /* (nl + 1,) first capsule of each link */
  const casadi_real* cap;  /* (ncap, 9) capsule ends a, b (frame coordinates), radius r,
                              h + r (h: half its length; a ball about its middle) and
                              1.5 h + r (the box bound's slack about its middle) */
  const int* spair;        /* (nself, 2) the self pairs' links */
} cs_col_fixed_t;

static const cs_col_fixed_t CS_COL[CS_NCOL] = CS_COL_TABLE;

/* A limit as the screen reads it: the robot's part and the scene's (cs_col_scene). */
typedef struct {
  int nl, npair, nobj, nf;
  const int* lf;
  const casadi_real* ball;
  const int* lcap;
  const casadi_real* cap;
  const int* pair;         /* (npair, 2) link, other link or -1 - obstacle */
  const int* kind;         /* (nobj,) 0 plane, 1 sphere, 2 capsule, 3 box */
} cs_col_t;

#define CS_COL_OBST 15   /* numbers per obstacle: R (column-major), t, size */
#define CS_COL_SLACK 1e-9 /* a ball test skips a pair only this far beyond the influence */
#define CS_COL_PIECES 4

/* The limits' settings as a step reads them: per limit its influence distance [m] and its
   rows' form (cstep_rows.c). cs_col_set: as last read from the limits (the GIL held); a
   batch's threads use a copy of their own (a single step of another DiffIK of the same
   structure may read its limits meanwhile). */
typedef struct {
  casadi_real gain, margin;
  int barrier;
} cs_col_form_t;
typedef struct {
  casadi_real influence[CS_NCOL];
  cs_col_form_t form[CS_NCOL];
} cs_col_settings;
static cs_col_settings cs_col_set;

static casadi_real cs_col_clamp01(casadi_real x) { return fmin(fmax(x, 0.0), 1.0); }

static casadi_real cs_col_dot(const casadi_real* a, const casadi_real* b) {
  return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}

/* distance of the segments [p1, q1] and [p2, q2] (proximity._segment_distance) */
static casadi_real cs_col_segments(const casadi_real* p1, const casadi_real* q1,
                                   const casadi_real* p2, const casadi_real* q2) {
  casadi_real d1[3], d2[3], r[3], x[3], a, e, f, c, b, den, s0, t0, s, t;
  int i;
  for (i = 0; i < 3; ++i) d1[i] = q1[i] - p1[i], d2[i] = q2[i] - p2[i], r[i] = p1[i] - p2[i];
  a = cs_col_dot(d1, d1), e = cs_col_dot(d2, d2), f = cs_col_dot(d2, r);
  c = cs_col_dot(d1, r), b = cs_col_dot(d1, d2);
  den = a * e - b * b;
  s0 = den > 1e-12 * a * e ? cs_col_clamp01((b * f - c * e) / den) : 0.0;
  t0 = (b * s0 + f) / e;
  s = t0 < 0 ? cs_col_clamp01(-c / a) : (t0 > 1 ? cs_col_clamp01((b - c) / a) : s0);
  t = cs_col_clamp01(t0);
  for (i = 0; i < 3; ++i) x[i] = p1[i] + s * d1[i] - p2[i] - t * d2[i];
  return sqrt(cs_col_dot(x, x));
}

/* signed distance of x (box frame) to the box of half sizes h, and its (sub)gradient g */
static casadi_real cs_col_box_sdf(const casadi_real* x, const casadi_real* h, casadi_real* g) {
  casadi_real d[3], o[3], sgn[3], out, m;
  int i;
  for (i = 0; i < 3; ++i) {
    d[i] = fabs(x[i]) - h[i];
    o[i] = fmax(d[i], 0.0);
    sgn[i] = (x[i] > 0 ? 1.0 : x[i] < 0 ? -1.0 : 0.0) + (x[i] == 0);
  }
  out = sqrt(cs_col_dot(o, o) + 1e-30);
  m = fmax(fmax(d[0], d[1]), d[2]);
  if (m > 0) {
    for (i = 0; i < 3; ++i) g[i] = sgn[i] * o[i] / out;
    return out;
  }
  g[0] = sgn[0] * (d[0] >= m);
  g[1] = sgn[1] * (d[0] >= m ? 0.0 : (casadi_real)(d[1] >= m));
  g[2] = sgn[2] * (fmax(d[0], d[1]) >= m ? 0.0 : 1.0);
  return m;
}

/* the signed distance of x (box frame) to the box of half sizes h (cs_col_box_sdf's value) */
static casadi_real cs_col_box_distance(const casadi_real* x, const casadi_real* h) {
  casadi_real d[3], o[3], m;
  int i;
  for (i = 0; i < 3; ++i) d[i] = fabs(x[i]) - h[i], o[i] = fmax(d[i], 0.0);
  m = fmax(fmax(d[0], d[1]), d[2]);
  return m > 0 ? sqrt(cs_col_dot(o, o) + 1e-30) : m;
}

/* R^T (y - t) of an obstacle's pose in p (R column-major, t) */
static void cs_col_local(const casadi_real* p, const casadi_real* y, casadi_real* x) {
  int i, j;
  for (j = 0; j < 3; ++j) {
    x[j] = 0.0;
    for (i = 0; i < 3; ++i) x[j] += p[i + 3 * j] * (y[i] - p[9 + i]);
  }
}

/* lower bound of the distance of the capsule [a, b], radius r, to obstacle `kind` of
   parameters p (proximity._capsule_obstacle) */
static casadi_real cs_col_obstacle(int kind, const casadi_real* a, const casadi_real* b,
                                   casadi_real r, const casadi_real* p, casadi_real* lip) {
  casadi_real xa[3], xb[3], u[3], w[3];
  int i;
  cs_col_local(p, a, xa);
  cs_col_local(p, b, xb);
  if (kind == 0) return *lip = fmin(xa[2], xb[2]) - r;
  if (kind == 1) { /* the ball's centre (the origin) to the segment */
    casadi_real t;
    for (i = 0; i < 3; ++i) u[i] = xb[i] - xa[i], w[i] = -xa[i];
    t = cs_col_clamp01(cs_col_dot(w, u) / cs_col_dot(u, u));
    for (i = 0; i < 3; ++i) w[i] = -xa[i] - t * u[i];
    return *lip = sqrt(cs_col_dot(w, w)) - p[12] - r;
  }
  if (kind == 2) {
    casadi_real e0[3] = {0.0, 0.0, -p[13] - 1e-9}, e1[3] = {0.0, 0.0, p[13]};
    return *lip = cs_col_segments(xa, xb, e0, e1) - p[12] - r;
  }
  { /* a box: per piece, the lower envelope of the tangent lines at its ends */
    casadi_real x[3], g0[3], g1[3], dd[3], f0, f1, low = INFINITY, fmin_;
    int k;
    for (i = 0; i < 3; ++i) dd[i] = (xb[i] - xa[i]) / CS_COL_PIECES;
    fmin_ = f0 = cs_col_box_sdf(xa, p + 12, g0);
    for (k = 1; k <= CS_COL_PIECES; ++k) {
      casadi_real sa, sb, ts, lo;
      for (i = 0; i < 3; ++i) x[i] = xa[i] + ((double)k / CS_COL_PIECES) * (xb[i] - xa[i]);
      f1 = cs_col_box_sdf(x, p + 12, g1);
      fmin_ = f1 < fmin_ ? f1 : fmin_;
      sa = cs_col_dot(g0, dd), sb = cs_col_dot(g1, dd);
      ts = (f1 - sb - f0) / (sa - sb + 1e-30);
      lo = sa >= 0 ? f0 : (sb <= 0 ? f1 : f0 + sa * cs_col_clamp01(ts));
      low = lo < low ? lo : low;
      f0 = f1;
      for (i = 0; i < 3; ++i) g0[i] = g1[i];
    }
    *lip = fmin_ - sqrt(cs_col_dot(dd, dd)) - r; /* (at most the bound, 1-Lipschitz) */
    return low - r;
  }
}

/* x = R y + t for the pose F (R row-major, t) */
static void cs_col_apply(const casadi_real* F, const casadi_real* y, casadi_real* x) {
  int i;
  for (i = 0; i < 3; ++i) x[i] = F[3 * i] * y[0] + F[3 * i + 1] * y[1] + F[3 * i + 2] * y[2] + F[9 + i];
}

/* the ends of link l's capsules in the base frame (once per screen) */
static const casadi_real* cs_col_ends(const cs_col_t* c, const casadi_real* F, int l,
                                      casadi_real* ends, signed char* have) {
  int k;
  if (!(have[l] & 1)) {
    for (k = c->lcap[l]; k < c->lcap[l + 1]; ++k) {
      cs_col_apply(F + 12 * c->lf[l], c->cap + 9 * k, ends + 6 * k);
      cs_col_apply(F + 12 * c->lf[l], c->cap + 9 * k + 3, ends + 6 * k + 3);
    }
    have[l] |= 1;
  }
  return ends;
}

/* What the screen of limit j has proved, a certificate any later step may use (kept per
   worker: the single steps' one, one per thread of a batch). Every bound below is
   1-Lipschitz in the capsules' ends (the distances of segments, of a segment to a plane, a
   point, a segment; a ball test's distance of centres; for a box, the smallest distance of
   the points where its bound's tangents touch less a piece's length, which the bound is at
   least): a pair whose links' ends moved by at most m_a and m_b since it was looked at has
   a bound at least its bound then less m_a + m_b. Each link's motion is accumulated from
   screen to screen in D[l] (the motion between two screens: |dt| + |dR|_2 |y|, the
   triangle inequality summing them), and a pair looked at keeps lam[i] = its bound then +
   D[a] + D[b] then: it needs no look while lam[i] - D[a] - D[b] is beyond the influence (an
   obstacle's D is D[nl] = 0). Nothing is lost at a look (the bound is kept at the poses it
   was computed at) and a free step costs each link's motion and one test per pair. The
   sums are rebased (lam[i] less its links' D, every D to 0) once a link's D passes
   CS_COL_REBASE, so they stay small against the slack; new obstacles start it afresh. */
typedef struct {
  int valid;
  casadi_real F[12 * CS_COL_MAXL]; /* each link's pose at the last screen */
  casadi_real p[CS_COL_OBST * CS_COL_MAXO + 1]; /* the slots and the table's stamp */
  casadi_real obj[4 * CS_COL_MAXO]; /* cs_col_objects of p */
  casadi_real lam[CS_COL_MAXP];
  casadi_real D[CS_COL_MAXL + 1];
  int pb[CS_COL_MAXP]; /* each pair's second link, nl for an obstacle */
  /* the scene's table as read from p (cs_col_scene): */
  cs_col_t c;
  int pair[2 * CS_COL_MAXP], kind[CS_COL_MAXO], take[CS_COL_MAXP];
  int ncp, mixed;           /* capsule pairs (0 without compiled rows), some pair not taken */
  int cp[6 * CS_COL_MAXCP]; /* per capsule pair: body pair, its 4 ends, its row */
} cs_col_cert_t;

/* Whether x (a number of the table) is an integer in [lo, hi). */
static int cs_col_in(casadi_real x, int lo, int hi) {
  return x >= lo && x < hi && x == (casadi_real)(int)x;
}

/* The scene's table of limit j read from its parameters p into cert (its cs_col_t view
   set): 0, or 1 for a table the step does not take (its steps then go the Python way). */
static int cs_col_scene(int j, const casadi_real* p, cs_col_cert_t* cert) {
  const cs_col_fixed_t* f = CS_COL + j;
  cs_col_t* c = &cert->c;
  const casadi_real* t = p + f->head;
  int i, e, nl = f->nl, npo, np_, ncp = 0;
  if (!cs_col_in(t[1], 0, f->slots + 1) || !cs_col_in(t[2], 0, nl * f->slots + 1)) return 1;
  c->nl = nl, c->nf = f->nf, c->lf = f->lf, c->ball = f->ball, c->lcap = f->lcap;
  c->cap = f->cap;
  c->nobj = (int)t[1];
  npo = (int)t[2];
  c->npair = np_ = f->nself + npo;
  for (i = 0; i < c->nobj; ++i) {
    if (!cs_col_in(p[f->o_kind + i], 0, 4)) return 1;
    cert->kind[i] = (int)p[f->o_kind + i];
  }
  for (i = 0; i < 2 * f->nself; ++i) cert->pair[i] = f->spair[i];
  for (i = 0; i < npo; ++i) {
    const casadi_real* x = p + f->o_pair + 2 * i;
    if (!cs_col_in(x[0], 0, nl) || !cs_col_in(x[1], 0, c->nobj)) return 1;
    cert->pair[2 * (f->nself + i)] = (int)x[0];
    cert->pair[2 * (f->nself + i) + 1] = -1 - (int)x[1];
  }
  for (i = 0; i < np_; ++i) cert->take[i] = p[f->o_take + i] != 0.0;
  if (CS_COL_ROWS[j]) {
    if (!cs_col_in(t[3], 0, CS_COL_MAXCP + 1)) return 1;
    ncp = (int)t[3];
    for (i = 0; i < ncp; ++i) {
      const casadi_real* x = p + f->o_cp + 6 * i;
      if (!cs_col_in(x[0], 0, np_) || !cs_col_in(x[5], 0, CS_COL_MAXCP)) return 1;
      for (e = 1; e < 5; ++e)
        if (!cs_col_in(x[e], -1, 2 * CS_COL_MAXC)) return 1;
      for (e = 0; e < 6; ++e) cert->cp[6 * i + e] = (int)x[e];
    }
  }
  cert->ncp = ncp;
  cert->mixed = t[4] != 0.0;
  c->pair = cert->pair;
  c->kind = cert->kind;
  return 0;
}

/* What a worker's screens keep: per limit its certificate and whether a pair was near at
   its last screen. */
typedef struct {
  cs_col_cert_t cert[CS_NCOL];
  int near[CS_NCOL];
  const cs_col_settings* set; /* the settings its steps use (NULL: cs_col_set) */
} cs_col_state;

/* What a worker's collision steps write (cs_col_step, cstep_rows.c): the QP with the rows,
   the capsule rows' values and the Jacobians, the active pairs, and the capsule-row
   functions' work arrays (the single steps': those cstep.py binds; a batch thread's: its
   own, of the sizes bound). */
#define CS_COL_MROWS (CS_M + CS_COL_MAXR)
typedef struct {
  casadi_real A[CS_COL_MROWS * CS_N], bu[CS_N + CS_COL_MROWS], bl[CS_N + CS_COL_MROWS],
      lam[CS_N + CS_COL_MROWS];
  int sense[CS_N + CS_COL_MROWS];
  casadi_real v[CS_COL_MAXCP], W[24 * CS_COL_MAXCP], J[CS_COL_MAXJ];
  long long act[CS_NCOL][CS_COL_MAXCP]; /* per limit: its active capsule pairs and their */
  casadi_real bound[CS_NCOL][CS_COL_MAXCP]; /* bounds at the last step solved here */
  int nact[CS_NCOL];
  casadi_int* iw[CS_NCOL];
  casadi_real* w[CS_NCOL];
} cs_col_buf;

/* the sizes of each limit's capsule-row work arrays (bound by cstep.py; 0: none) */
static long cs_col_rows_niw[CS_NCOL], cs_col_rows_nw[CS_NCOL];

static void cs_col_buf_free(cs_col_buf* b) {
  int j;
  if (!b) return;
  for (j = 0; j < CS_NCOL; ++j) free(b->iw[j]), free(b->w[j]);
  free(b);
}

/* A batch thread's buffers, its work arrays allocated, or NULL (no memory). */
static cs_col_buf* cs_col_buf_new(void) {
  cs_col_buf* b = (cs_col_buf*)calloc(1, sizeof(cs_col_buf));
  int j;
  if (!b) return 0;
  for (j = 0; j < CS_NCOL; ++j) {
    b->iw[j] = (casadi_int*)malloc(sizeof(casadi_int) * (size_t)(cs_col_rows_niw[j] + 1));
    b->w[j] = (casadi_real*)malloc(sizeof(casadi_real) * (size_t)(cs_col_rows_nw[j] + 1));
    if (!b->iw[j] || !b->w[j]) {
      cs_col_buf_free(b);
      return 0;
    }
  }
  return b;
}

/* the accumulated motion [m] past which a limit's sums are rebased */
#define CS_COL_REBASE 1.0

/* the centre of link l's ball in the base frame (once per screen) */
static const casadi_real* cs_col_centre(const cs_col_t* c, const casadi_real* F, int l,
                                        casadi_real* centre, signed char* have) {
  if (!(have[l] & 2)) {
    cs_col_apply(F + 12 * c->lf[l], c->ball + 6 * l, centre + 3 * l);
    have[l] |= 2;
  }
  return centre + 3 * l;
}

/* The bounds of pair i: returns a lower bound of it, 1-Lipschitz as above, and sets *near
   when a capsule pair's own bound (the screen's formula) is below the influence (the
   value is then -INFINITY: the look stopped there). */
static casadi_real cs_col_pair(const cs_col_t* c, int i, const casadi_real* F,
                               const casadi_real* p, const casadi_real* obj,
                               casadi_real* centre, casadi_real* ends,
                               signed char* have, casadi_real influence, int* near) {
  int la = c->pair[2 * i], lb = c->pair[2 * i + 1], l, ka, kb;
  const casadi_real* ca_ = cs_col_centre(c, F, la, centre, have);
  casadi_real reach = influence + CS_COL_SLACK, d[3], low = INFINITY, v;
  const casadi_real* E;
  if (lb >= 0) {
    const casadi_real* cb = cs_col_centre(c, F, lb, centre, have);
    d[0] = ca_[0] - cb[0], d[1] = ca_[1] - cb[1], d[2] = ca_[2] - cb[2];
    v = sqrt(cs_col_dot(d, d)) - c->ball[6 * la + 3] - c->ball[6 * lb + 3];
    if (v >= reach) return v; /* the links' balls apart */
    cs_col_ends(c, F, la, ends, have);
    E = cs_col_ends(c, F, lb, ends, have);
    for (ka = c->lcap[la]; ka < c->lcap[la + 1]; ++ka)
      for (kb = c->lcap[lb]; kb < c->lcap[lb + 1]; ++kb) {
        for (l = 0; l < 3; ++l)
          d[l] = 0.5 * (E[6 * ka + l] + E[6 * ka + 3 + l] - E[6 * kb + l] - E[6 * kb + 3 + l]);
        v = sqrt(cs_col_dot(d, d)) - c->cap[9 * ka + 7] - c->cap[9 * kb + 7];
        if (v < reach) { /* their balls meet: the screen's bound */
          v = cs_col_segments(E + 6 * ka, E + 6 * ka + 3, E + 6 * kb, E + 6 * kb + 3)
              - (c->cap[9 * ka + 6] + c->cap[9 * kb + 6]);
          if (v < influence) { *near = 1; return -INFINITY; }
        }
        low = v < low ? v : low;
      }
    return low;
  }
  {
    int o = -1 - lb, kind = c->kind[o];
    const casadi_real* ob = obj + 4 * o;
    const casadi_real* po = p + CS_COL_OBST * o;
    casadi_real x[3], mid[3], lip;
    if (kind == 0) {
      d[0] = ca_[0] - po[9], d[1] = ca_[1] - po[10], d[2] = ca_[2] - po[11];
      v = cs_col_dot(d, ob) - c->ball[6 * la + 3];
    } else if (kind == 3) {
      /* the box bound of a capsule of the link is at least the distance of the ball's
         centre to the box less the ball's radius and one piece of its segment (the distance
         is 1-Lipschitz; a piece's tangent lines fall by at most its length) */
      cs_col_local(po, ca_, x);
      v = cs_col_box_distance(x, po + 12) - c->ball[6 * la + 3] - c->ball[6 * la + 4];
    } else {
      d[0] = ca_[0] - ob[0], d[1] = ca_[1] - ob[1], d[2] = ca_[2] - ob[2];
      v = sqrt(cs_col_dot(d, d)) - c->ball[6 * la + 3] - ob[3];
    }
    if (v >= reach) return v;
    E = cs_col_ends(c, F, la, ends, have);
    for (ka = c->lcap[la]; ka < c->lcap[la + 1]; ++ka) {
      const casadi_real* e = E + 6 * ka;
      for (l = 0; l < 3; ++l) mid[l] = 0.5 * (e[l] + e[3 + l]);
      v = -INFINITY;
      if (kind == 3) { /* its middle's distance less the box bound's slack */
        cs_col_local(po, mid, x);
        v = cs_col_box_distance(x, po + 12) - c->cap[9 * ka + 8];
      } else if (kind != 0) {
        for (l = 0; l < 3; ++l) x[l] = mid[l] - ob[l];
        v = sqrt(cs_col_dot(x, x)) - c->cap[9 * ka + 7] - ob[3];
      }
      if (v < reach) {
        if (cs_col_obstacle(kind, e, e + 3, c->cap[9 * ka + 6], po, &lip) < influence) {
          *near = 1;
          return -INFINITY;
        }
        v = lip;
      }
      low = v < low ? v : low;
    }
    return low;
  }
}

/* The obstacles of cs_col_pair: per obstacle (4 numbers), a plane's normal, else the centre
   and radius of a ball containing it. */
static void cs_col_objects(const cs_col_t* c, const casadi_real* p, casadi_real* obj) {
  int l;
  for (l = 0; l < c->nobj; ++l) {
    const casadi_real* po = p + CS_COL_OBST * l;
    casadi_real* o = obj + 4 * l;
    o[0] = po[9], o[1] = po[10], o[2] = po[11];
    if (c->kind[l] == 0) o[0] = po[6], o[1] = po[7], o[2] = po[8], o[3] = 0.0;
    else if (c->kind[l] == 1) o[3] = po[12];
    else if (c->kind[l] == 2) o[3] = po[12] + po[13];
    else o[3] = sqrt(po[12] * po[12] + po[13] * po[13] + po[14] * po[14]);
  }
}

/* Whether some pair of limit j is closer than `influence` by the screen's bound (the
   certificate cert only spares the looks at pairs it proves apart: the answer is that of a
   look at every pair). */
static int cs_col_screen1(int j, const casadi_real* F, const casadi_real* p,
                          casadi_real influence, cs_col_cert_t* cert) {
  const cs_col_t* c = &cert->c;
  casadi_real centre[3 * CS_COL_MAXL], ends[6 * CS_COL_MAXC];
  casadi_real* D = cert->D;
  const casadi_real reach = influence + CS_COL_SLACK;
  signed char have[CS_COL_MAXL];
  int i, l, near = 0, rebase = 0, looked = 0;
  size_t np_ = sizeof(casadi_real) * (CS_COL[j].head + 1); /* the slots and the stamp */
  if (!cert->valid || memcmp(p, cert->p, np_)) { /* afresh */
    cert->valid = 0;
    if (cs_col_scene(j, p, cert)) return 1; /* (a table it does not take: Python) */
    for (l = 0; l < c->nl; ++l) memcpy(cert->F + 12 * l, F + 12 * c->lf[l], sizeof(casadi_real) * 12);
    memcpy(cert->p, p, np_);
    cs_col_objects(c, p, cert->obj);
    for (i = 0; i < c->npair; ++i) {
      cert->lam[i] = -INFINITY;
      cert->pb[i] = c->pair[2 * i + 1] >= 0 ? c->pair[2 * i + 1] : c->nl;
    }
    for (l = 0; l <= c->nl; ++l) D[l] = 0.0;
    cert->valid = 1;
  } else {
    for (l = 0; l < c->nl; ++l) { /* how far each link's ends moved since the last screen:
                                     |dt| + |dR|_2 |y|, |dR|_2 = |dR|_F / sqrt 2 for two
                                     rotations */
      const casadi_real* f = F + 12 * c->lf[l];
      casadi_real* r = cert->F + 12 * l;
      casadi_real x0 = f[0] - r[0], x1 = f[1] - r[1], x2 = f[2] - r[2], x3 = f[3] - r[3],
                  x4 = f[4] - r[4], x5 = f[5] - r[5], x6 = f[6] - r[6], x7 = f[7] - r[7],
                  x8 = f[8] - r[8], t0 = f[9] - r[9], t1 = f[10] - r[10], t2 = f[11] - r[11];
      casadi_real r2 = x0 * x0 + x1 * x1 + x2 * x2 + x3 * x3 + x4 * x4 + x5 * x5 + x6 * x6
                       + x7 * x7 + x8 * x8;
      casadi_real dl = (sqrt(t0 * t0 + t1 * t1 + t2 * t2) + sqrt(0.5 * r2) * c->ball[6 * l + 5])
                       * (1 + 1e-12);
      memcpy(r, f, sizeof(casadi_real) * 12);
      D[l] += dl;
      rebase |= D[l] > CS_COL_REBASE;
    }
    if (rebase) { /* each pair's bound at its look less the motion since, every D to 0 */
      for (i = 0; i < c->npair; ++i) cert->lam[i] -= D[c->pair[2 * i]] + D[cert->pb[i]];
      for (l = 0; l < c->nl; ++l) D[l] = 0.0;
    }
  }
  for (i = 0; i < c->npair; ++i) {
    casadi_real moved = D[c->pair[2 * i]] + D[cert->pb[i]], v;
    if (cert->lam[i] - moved >= reach) continue; /* proved apart */
    if (!looked) { /* (the links' centres and capsule ends: as the pairs need them) */
      looked = 1;
      for (l = 0; l < c->nl; ++l) have[l] = 0;
    }
    v = cs_col_pair(c, i, F, p, cert->obj, centre, ends, have, influence, &near);
    if (near) return 1;
    cert->lam[i] = v + moved;
  }
  return 0;
}

/* The screen of every limit on the evaluated tasks' outputs e: s->near[j] set; 1 when a
   pair of some limit is near. */
static int cs_col_screen(cs_col_state* s, const casadi_real** in, const casadi_real* e) {
  const cs_col_settings* set = s->set ? s->set : &cs_col_set;
  int j, any = 0;
  for (j = 0; j < CS_NCOL; ++j) {
    s->near[j] = cs_col_screen1(j, e + CS_COL[j].fout, in[CS_COL[j].pin],
                                set->influence[j], s->cert + j);
    any |= s->near[j];
  }
  return any;
}

/* defined in cstep_rows.c, after cstep.c */
struct cs_work;
static int cs_col_declined(const casadi_real** in);
static int cs_col_step(const casadi_real** in, casadi_real dt, const casadi_real* Hreg,
                       const casadi_real* G, const casadi_real* h, struct cs_work* k);
static cs_col_buf cs_col_buf_1; /* the single steps' (cstep_rows.c) */
#ifdef OPTIK_EXTENSION
static void cs_col_release(PyObject** ds);
static int cs_col_limits(PyObject* seq, int pairs, PyObject** lims, PyObject** ds);
static int cs_col_inputs(PyObject* d, PyObject* robot, PyObject* clims, PyObject* versions,
                         const casadi_real** in, Py_ssize_t* k, PyObject** lims,
                         PyObject** ds);
static int cs_col_finish(PyObject* const* lims, PyObject* const* ds);
#endif
