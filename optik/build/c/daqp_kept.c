/* ---- DAQP with a kept workspace: daqp_quadprog less its allocations ----

   Shared by the compiled DiffIK step (cstep.c) and the compiled SQP loop (nlp_sqp.c): their
   Python side puts this text before theirs (optik.build.daqp_kept_c()).

   DAQP's entry points (from the library cstep.py compiles from the vendored sources, or the
   daqp module's), given to dk_bind: daqp_quadprog and daqp_default_settings, then (all or
   none; without them every QP is daqp_quadprog's one-shot call) setup_daqp_main,
   daqp_update_ldp, daqp_solve, free_daqp_workspace and free_daqp_ldp.

   daqp_quadprog sets up a workspace (allocate_daqp_workspace, setup_daqp_ldp), solves and
   frees it, every call. Here the workspace is set up by the first solve and kept (a dk_daqp
   per work block of its user: per step structure, per thread, per program); every later
   solve first puts it back in the state a fresh allocation leaves (the iterate zero, no
   proximal directions, no working set, state 0: nothing of the previous QP is re-used),
   then forms the LDP with the mask setup_daqp_ldp uses -- the constraint senses included,
   so a working set a caller marks in them is activated as daqp_quadprog activates it -- and
   solves: the same operations on the same data as daqp_quadprog, so the same answer bit for
   bit. The QP's structure (n, m, ms, no soft or binary constraints) is the caller's, fixed
   at compile time. A solve that leaves a part daqp_quadprog would have allocated on the way
   (equality elimination, branch and bound, hierarchy, AVI, soft weights) drops the
   workspace: the next one sets it up again. */
typedef void (*dk_quadprog_t)(DAQPResult*, DAQPProblem*, DAQPSettings*);
typedef void (*dk_settings_t)(DAQPSettings*);
typedef int (*dk_setup_t)(DAQPProblem*, DAQPWorkspace*, c_float*, int);
typedef int (*dk_update_t)(int, DAQPWorkspace*, DAQPProblem*);
typedef void (*dk_wsolve_t)(DAQPResult*, DAQPWorkspace*);
typedef void (*dk_free_t)(DAQPWorkspace*);
static dk_quadprog_t dk_quadprog = 0;
static dk_setup_t dk_setup = 0;
static dk_update_t dk_update = 0;
static dk_wsolve_t dk_wsolve = 0;
static dk_free_t dk_free_ws = 0, dk_free_ldp = 0;
static DAQPSettings dk_defaults; /* daqp_default_settings' */

static void dk_bind(void* quadprog, void* default_settings, void* setup, void* update,
                    void* solve, void* free_ws, void* free_ldp) {
  dk_quadprog = (dk_quadprog_t)quadprog;
  ((dk_settings_t)default_settings)(&dk_defaults);
  if (setup && update && solve && free_ws && free_ldp) {
    dk_setup = (dk_setup_t)setup;
    dk_update = (dk_update_t)update;
    dk_wsolve = (dk_wsolve_t)solve;
    dk_free_ws = (dk_free_t)free_ws;
    dk_free_ldp = (dk_free_t)free_ldp;
  }
}

typedef struct {
  DAQPWorkspace w;
  DAQPSettings settings; /* the workspace's settings (set by the caller before a solve) */
  c_float *u, *xold;     /* the iterate buffers as allocated (check_unconstrained swaps them) */
  int ready;
} dk_daqp;

#define DK_MASK (DAQP_UPDATE_unconstrained | DAQP_UPDATE_eliminate | DAQP_UPDATE_M \
                 | DAQP_UPDATE_d | DAQP_UPDATE_sense | DAQP_UPDATE_Rinv | DAQP_UPDATE_v)

static void dk_drop(dk_daqp* p) {
  if (!p->ready) return;
  p->w.u = p->w.x = p->u; /* the buffers it allocated, whatever the last solve swapped */
  p->w.xold = p->xold;
  p->w.settings = 0;      /* ours: not freed */
  dk_free_ws(&p->w);
  dk_free_ldp(&p->w);
  p->ready = 0;
}

/* The QP of n variables, as daqp_quadprog(r, qp, &p->settings) solves it. */
static void dk_solve(dk_daqp* p, DAQPResult* r, DAQPProblem* qp, int n) {
  DAQPWorkspace* w = &p->w;
  int i, flag;
  if (!dk_setup) { /* no kept workspace: DAQP's own one-shot call */
    dk_quadprog(r, qp, &p->settings);
    return;
  }
  if (!p->ready) { /* the first solve: daqp_quadprog's setup, kept */
    memset(w, 0, sizeof(*w));
    w->settings = &p->settings;
    flag = dk_setup(qp, w, &r->setup_time, DAQP_UPDATE_unconstrained | DAQP_UPDATE_eliminate);
    r->exitflag = flag;
    if (flag < 0) return; /* (setup_daqp_main freed what it allocated) */
    p->u = w->u;
    p->xold = w->xold;
    p->ready = 1;
  } else { /* as allocate_daqp_workspace and allocate_daqp_ldp leave it */
    w->settings = &p->settings;
    w->u = w->x = p->u;
    w->xold = p->xold;
    memset(w->u, 0, (size_t)n * sizeof(c_float));
    memset(w->prox_mask, 0, (size_t)n * sizeof(int));
    for (i = 0; i < n; ++i) w->scaling[i] = 1;
    w->n_prox = 0;
    w->state = 0;
    w->soft_slack = 0;
    w->outer_iter = 1;
    w->sing_ind = DAQP_EMPTY_IND; /* reset_daqp_workspace */
    w->n_active = 0;
    w->reuse_ind = 0;
    flag = dk_update(DK_MASK, w, qp);
    r->exitflag = flag;
    if (flag < 0) {
      dk_drop(p);
      return;
    }
  }
  dk_wsolve(r, w);
  if (w->eq || w->bnb || w->hierarchy || w->avi || w->rho_ls || !w->v || !w->Rinv)
    dk_drop(p); /* not the plain dense QP this workspace is kept for */
}
