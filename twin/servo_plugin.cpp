// The twin's joint servo as a PyBullet plugin: the formula of twin/servo.py (models "motor" and "pd_clip", with
// deadband, viscous and Coulomb friction, and the fast mode's implicit step) run in PyBullet's pre-tick callback,
// before every internal physics step.
//
// Built and loaded by twin/native.py, which says when it is used and when the Python servo runs instead. The
// plugin needs no Bullet sources: it calls the b3 C API that PyBullet's own module exports, and is linked against
// that module, so it always speaks to the PyBullet it runs in. The few declarations it needs are below.
//
// One plugin instance per physics client (loadPlugin) takes a Slot from a static table; Python opens the same
// library with ctypes (the same file: the same handle, the same table) and reads and writes its slot directly
// (twin/native.py's Slot mirrors the struct: keep them in step; slot_size() lets Python check). Per control tick
// Python writes the command and a new `tick` number, and calls stepSimulation once (PyBullet's time step is the
// control period, numSubSteps the physics steps in it). After the tick's last sub-step the post-tick callback
// puts in `out` what Python reads back as one list: the servo's output and saturation bits, the tick's number if
// every sub-step ran and was read, and the state after it (the joints, the cup's frame, the blocks' poses), which
// Python would otherwise ask PyBullet for in three kinds of call.
//
// Built with -ffp-contract=off and without fast-math, and every expression is written in the order the compiled
// Python evaluates it, so the torques are the Python servo's to the last bit (tests/twin/test_native.py).
#include <math.h>
#include <string.h>

#ifndef TWIN_API_VERSION
#error "build with -DTWIN_API_VERSION=<pybullet.getAPIVersion()>: the plugin must answer PyBullet's version check"
#endif

extern "C" {

// --- the part of PyBullet's C API (examples/SharedMemory/PhysicsClientC_API.h) this plugin calls
typedef struct b3PhysicsClientHandle__ { int unused; } * b3PhysicsClientHandle;
typedef struct b3SharedMemoryCommandHandle__ { int unused; } * b3SharedMemoryCommandHandle;
typedef struct b3SharedMemoryStatusHandle__ { int unused; } * b3SharedMemoryStatusHandle;

b3SharedMemoryCommandHandle b3RequestActualStateCommandInit(b3PhysicsClientHandle client, int bodyUniqueId);
b3SharedMemoryStatusHandle b3SubmitClientCommandAndWaitStatus(b3PhysicsClientHandle client,
                                                              b3SharedMemoryCommandHandle command);
int b3GetStatusActualState(b3SharedMemoryStatusHandle status, int* bodyUniqueId, int* numDegreeOfFreedomQ,
                           int* numDegreeOfFreedomU, const double* rootLocalInertialFrame[],
                           const double* actualStateQ[], const double* actualStateQdot[],
                           const double* jointReactionForces[]);
b3SharedMemoryCommandHandle b3JointControlCommandInit2(b3PhysicsClientHandle client, int bodyUniqueId,
                                                       int controlMode);
int b3JointControlSetDesiredForceTorque(b3SharedMemoryCommandHandle command, int dofIndex, double value);
b3SharedMemoryCommandHandle b3CalculateMassMatrixCommandInit(b3PhysicsClientHandle client, int bodyUniqueId,
                                                             const double* jointPositionsQ, int dofCountQ);
void b3CalculateMassMatrixSetFlags(b3SharedMemoryCommandHandle command, int flags);
int b3GetStatusMassMatrix(b3PhysicsClientHandle client, b3SharedMemoryStatusHandle status, int* dofCount,
                          double* massMatrix);
int b3RequestActualStateCommandComputeForwardKinematics(b3SharedMemoryCommandHandle command,
                                                        int computeForwardKinematics);
struct b3LinkState {  // SharedMemoryPublic.h
    double m_worldPosition[3];
    double m_worldOrientation[4];
    double m_localInertialPosition[3];
    double m_localInertialOrientation[4];
    double m_worldLinkFramePosition[3];
    double m_worldLinkFrameOrientation[4];
    double m_worldLinearVelocity[3];
    double m_worldAngularVelocity[3];
    double m_worldAABBMin[3];
    double m_worldAABBMax[3];
};
int b3GetLinkState(b3PhysicsClientHandle client, b3SharedMemoryStatusHandle status, int linkIndex,
                   struct b3LinkState* state);

// The plugin context (plugins/b3PluginContext.h): its first two fields, all this plugin uses; PyBullet passes a
// pointer to the whole struct. The plugin arguments' first field is the text, read through a char pointer.
struct b3PluginContext {
    b3PhysicsClientHandle m_physClient;
    void* m_userPointer;
};
struct b3PluginArguments;

// --- the servo
#define NJ 6
#define MAX_SLOTS 1024  // twin/native.py's MAX_SLOTS
#define QD_EPS 0.01  // twin.servo.QD_EPS
#define MODEL_MOTOR 0
#define MODEL_PD_CLIP 1
#define NCACHE 16  // gains kept per mass matrix, by the set of slopes they were computed for
#define MAX_BLOCKS 20  // twin/native.py's MAX_BLOCKS: the block poses read after a tick
#define NOUT (NJ + 2 + 2 * NJ + 7 + 7 * MAX_BLOCKS)

struct Slot {  // mirrored by twin/native.py's Slot: keep in step
    // set once, by Python
    int in_use;          // a plugin instance holds this slot (set by initPlugin)
    int enabled;         // the servo runs (Python sets it once the constants are in)
    int arm;             // the arm's body id
    int model;           // MODEL_MOTOR or MODEL_PD_CLIP
    int torque_mode;     // PyBullet's TORQUE_CONTROL
    int qidx[NJ];        // each joint's index into the state's q and qdot
    int uidx[NJ];
    double g1[NJ];       // motor: the duty per radian of error and per rad/s (gp, gd); pd_clip: kp, kd
    double g2[NJ];
    double S[NJ];        // motor: the stall torque at the supply; pd_clip: tau_max
    double B[NJ];        // motor: the back-EMF slope (unused by pd_clip)
    double visc[NJ];
    double coul[NJ];
    double db[NJ];       // deadband (rad)
    // per tick
    double cmd[NJ];      // in: the commanded angles
    int tick;            // in: the tick's number (Python's count): a new one starts a tick
    int last_tick;       // the tick the counts below are of
    double u[NJ];        // out: the servo's output on the last sub-step (the tau<j> probe)
    int sat;             // out: bit j set if joint j saturated on a sub-step of the tick
    int sub;             // out: sub-steps run in the tick
    int failed;          // out: sub-steps on which the joints could not be read (the servo did nothing)
    int inexact;         // out: joint torques left an ulp off after three commands (none expected)
    double acc[NJ];      // the torques in the engine's accumulator this stepSimulation call (see preTick)
    // the fast mode's implicit step (twin.servo.implicit_torque), set once by Python but for M
    int implicit;        // take the damping implicitly
    int first;           // no step yet: the first applies the formula's torque
    int mass_new;        // the mass matrix in M is new: the gains of the last one no longer hold
    int gain_failed;     // out: steps whose (M + h diag(k)) had no Cholesky factor (the formula's torque applied)
    double h;            // the physics step (s)
    double lead;         // the position error is taken this far ahead along the speed (s)
    double reuse;        // M is read again at a tick's start once a joint is this far (rad) from where it was read
    int have_mq;         // M has been read, at mq
    int mass_reads;      // out: the times M was read
    double mq[NJ];
    double kband[NJ];    // the slope -d tau / d qd in the proportional band (motor: S gd + B; pd_clip: kd)
    double kclip[NJ];    // motor: the slope with the duty clipped, the back-EMF's B (pd_clip: unused)
    double M[NJ * NJ];   // in: the arm's mass matrix, row-major
    double p[NJ];        // the last step's speeds
    double r[NJ];        // the last step's applied torques
    int ncache, cnext;   // gains kept, and where the next goes
    double ckey[NCACHE][NJ];
    double cG[NCACHE][NJ * NJ];
    // the state after a tick, read after its last sub-step (postTick) with the calls PyBullet's own getJointStates,
    // getLinkState(computeForwardKinematics=1) and getBasePositionAndOrientation make, set once by Python but for out
    int substeps;        // the sub-steps of a tick: the state is read after the last
    int cup_link;        // the link whose frame is read
    int nblocks;         // the blocks whose poses are read (at most MAX_BLOCKS)
    int blocks[MAX_BLOCKS];
    int read;            // out: 1 once the state after the tick's last sub-step is in `out`
    double out[NOUT];    // out: u, sat, the tick's number once it ran exactly `substeps` sub-steps and each was
                         // read (else -1, or an older tick's if none ran), q, qdot (by joint), the cup link's
                         // frame (x, y, z, qx, qy, qz, qw), each block's pose
};

static Slot g_slots[MAX_SLOTS];

__attribute__((visibility("default"))) Slot* slot_at(int i) { return (i >= 0 && i < MAX_SLOTS) ? &g_slots[i] : 0; }
__attribute__((visibility("default"))) int slot_size(void) { return (int)sizeof(Slot); }
__attribute__((visibility("default"))) int slots_free(void)
{
    int n = 0;
    for (int i = 0; i < MAX_SLOTS; i++) n += !g_slots[i].in_use;
    return n;
}

// The servo's torques for joint states q, v (indexed by joint) and the slot's command; u, the servo output, and
// k, its slopes -d tau / d qd less the Coulomb friction's (for the implicit step); returns the saturation bits.
// The formula of twin/servo.py, term by term and in its order.
__attribute__((visibility("default"))) int servo_torques(const Slot* s, const double* q_in, const double* v,
                                                        double* tau, double* u, double* k)
{
    int sat = 0;
    double q[NJ];
    for (int j = 0; j < NJ; j++) q[j] = s->lead != 0.0 ? q_in[j] + v[j] * s->lead : q_in[j];
    for (int j = 0; j < NJ; j++) {
        k[j] = s->kband[j];
        double e = s->cmd[j] - q[j];
        const double db = s->db[j];
        if (db > 0.0) e = e > db ? e - db : (e < -db ? e + db : 0.0);
        double x;
        if (s->model == MODEL_PD_CLIP) {
            x = s->g1[j] * e - s->g2[j] * v[j];
            const double m = s->S[j];
            if (x > m) { x = m; sat |= 1 << j; k[j] = 0.0; }
            else if (x < -m) { x = -m; sat |= 1 << j; k[j] = 0.0; }
        } else {
            double d = s->g1[j] * e - s->g2[j] * v[j];
            if (d > 1.0) { d = 1.0; sat |= 1 << j; k[j] = s->kclip[j]; }
            else if (d < -1.0) { d = -1.0; sat |= 1 << j; k[j] = s->kclip[j]; }
            const double S = s->S[j];
            x = S * d - s->B[j] * v[j];
            if (x > S) { x = S; sat |= 1 << j; k[j] = 0.0; }
            else if (x < -S) { x = -S; sat |= 1 << j; k[j] = 0.0; }
        }
        u[j] = x;
        double t = x;
        if (s->visc[j] > 0.0) {
            t = t - s->visc[j] * v[j];
            k[j] = k[j] + s->visc[j];
        }
        if (s->coul[j] > 0.0) {
            const double a = v[j] > QD_EPS ? v[j] : (v[j] < -QD_EPS ? -v[j] : QD_EPS);
            t = t - s->coul[j] * v[j] / a;
        }
        tau[j] = t;
    }
    return sat;
}

// (a + h diag(k))^-1 row-major into g, for a symmetric positive definite a (its lower triangle read), by Cholesky
// a = L L^T and a^-1 = W^T W with W = L^-1: twin.servo.spd_inverse, operation for operation. 0 when a pivot is not
// positive.
__attribute__((visibility("default"))) int implicit_gain(const double* M, const double* k, double h, double* g)
{
    double a[NJ * NJ], l[NJ][NJ], w[NJ][NJ], rj[NJ];
    for (int i = 0; i < NJ * NJ; i++) a[i] = M[i];
    for (int i = 0; i < NJ; i++) a[7 * i] = a[7 * i] + h * k[i];
    for (int j = 0; j < NJ; j++) {
        double s = a[NJ * j + j];
        for (int m = 0; m < j; m++) s = s - l[j][m] * l[j][m];
        if (!(s > 0.0)) return 0;
        l[j][j] = sqrt(s);
        rj[j] = 1.0 / l[j][j];
        for (int i = j + 1; i < NJ; i++) {
            double x = a[NJ * i + j];
            for (int m = 0; m < j; m++) x = x - l[i][m] * l[j][m];
            l[i][j] = x * rj[j];
        }
    }
    for (int i = 0; i < NJ; i++) {
        w[i][i] = rj[i];
        for (int j = 0; j < i; j++) {
            double x = l[i][j] * w[j][j];
            for (int m = j + 1; m < i; m++) x = x + l[i][m] * w[m][j];
            w[i][j] = -(x) * rj[i];
        }
    }
    for (int i = 0; i < NJ; i++)
        for (int j = i; j < NJ; j++) {
            double x = w[j][i] * w[j][j];
            for (int m = j + 1; m < NJ; m++) x = x + w[m][i] * w[m][j];
            g[NJ * i + j] = g[NJ * j + i] = x;
        }
    return 1;
}

// The fast mode's torque from the formula's t and slopes k at speeds v (twin.servo.implicit_torque, as the
// compiled Python servo unrolls it): r = t - k dv, dv = (M + h diag(k))^-1 (h (t - r_last) + M (v - v_last)).
static void implicit_step(Slot* s, const double* v, const double* t, const double* k, double* out)
{
    if (s->mass_new) {
        s->mass_new = 0;
        s->ncache = 0;
        s->cnext = 0;
    }
    if (s->first) {
        s->first = 0;
        for (int j = 0; j < NJ; j++) out[j] = t[j];
    } else {
        const double* G = 0;
        for (int c = 0; c < s->ncache && !G; c++)
            if (memcmp(s->ckey[c], k, sizeof(double) * NJ) == 0) G = s->cG[c];
        if (!G) {
            const int c = s->cnext;
            double g[NJ * NJ];
            if (!implicit_gain(s->M, k, s->h, g)) {  // kept nowhere: the cache holds only gains that are
                s->gain_failed++;
                for (int j = 0; j < NJ; j++) out[j] = t[j];
                for (int j = 0; j < NJ; j++) s->p[j] = v[j];
                for (int j = 0; j < NJ; j++) s->r[j] = out[j];
                return;
            }
            memcpy(s->cG[c], g, sizeof(g));
            memcpy(s->ckey[c], k, sizeof(double) * NJ);
            G = s->cG[c];
            s->cnext = (c + 1) % NCACHE;
            if (s->ncache < NCACHE) s->ncache++;
        }
        double e[NJ], y[NJ];
        for (int i = 0; i < NJ; i++) e[i] = v[i] - s->p[i];
        for (int i = 0; i < NJ; i++) {
            double x = s->h * (t[i] - s->r[i]);
            for (int m = 0; m < NJ; m++) x = x + s->M[NJ * i + m] * e[m];
            y[i] = x;
        }
        for (int i = 0; i < NJ; i++) {
            double x = G[NJ * i] * y[0];
            for (int m = 1; m < NJ; m++) x = x + G[NJ * i + m] * y[m];
            out[i] = t[i] - k[i] * x;
        }
    }
    for (int j = 0; j < NJ; j++) s->p[j] = v[j];
    for (int j = 0; j < NJ; j++) s->r[j] = out[j];
}

// At a tick's start (its first physics step, joints at q): the arm's mass matrix into M where no M has been read
// yet or a joint has moved `reuse` from where it was (twin.engine.ServoEngine.mass, the Python servo's rule); 0 if PyBullet
// gave none.
static int read_mass(Slot* s, b3PhysicsClientHandle cl, const double* q)
{
    if (s->have_mq) {
        double most = 0.0;
        for (int j = 0; j < NJ; j++) {
            const double d = q[j] > s->mq[j] ? q[j] - s->mq[j] : s->mq[j] - q[j];
            if (d > most) most = d;
        }
        if (most < s->reuse) return 1;
    }
    b3SharedMemoryCommandHandle cmd = b3CalculateMassMatrixCommandInit(cl, s->arm, q, NJ);
    b3CalculateMassMatrixSetFlags(cmd, 0);
    b3SharedMemoryStatusHandle st = b3SubmitClientCommandAndWaitStatus(cl, cmd);
    int n = 0;
    if (!st || !b3GetStatusMassMatrix(cl, st, &n, 0) || n != NJ) return 0;
    b3GetStatusMassMatrix(cl, st, 0, s->M);
    for (int j = 0; j < NJ; j++) s->mq[j] = q[j];
    s->have_mq = 1;
    s->mass_new = 1;
    s->mass_reads++;
    return 1;
}

__attribute__((visibility("default"))) int initPlugin_twinServo(struct b3PluginContext* context)
{
    for (int i = 0; i < MAX_SLOTS; i++) {
        if (!g_slots[i].in_use) {
            memset(&g_slots[i], 0, sizeof(Slot));
            g_slots[i].in_use = 1;
            context->m_userPointer = &g_slots[i];
            return TWIN_API_VERSION;
        }
    }
    return -1;  // every slot taken: PyBullet refuses the plugin, and the twin runs the Python servo
}

__attribute__((visibility("default"))) void exitPlugin_twinServo(struct b3PluginContext* context)
{
    Slot* s = (Slot*)context->m_userPointer;
    if (s) {
        s->enabled = 0;
        s->in_use = 0;
    }
    context->m_userPointer = 0;
}

// "slot": the index of this client's slot, for Python to find it.
__attribute__((visibility("default"))) int executePluginCommand_twinServo(struct b3PluginContext* context,
                                                                          const struct b3PluginArguments* args)
{
    Slot* s = (Slot*)context->m_userPointer;
    if (!s) return -1;
    if (strcmp((const char*)args, "slot") == 0) return (int)(s - g_slots);
    return -2;
}

__attribute__((visibility("default"))) int preTickPluginCallback_twinServo(struct b3PluginContext* context)
{
    Slot* s = (Slot*)context->m_userPointer;
    if (!s || !s->enabled) return 0;
    b3PhysicsClientHandle cl = context->m_physClient;
    if (s->tick != s->last_tick) {  // a new stepSimulation call: the engine cleared its accumulator after the last
        s->last_tick = s->tick;
        s->sub = s->sat = s->failed = s->gain_failed = s->read = 0;
        s->out[NJ + 1] = -1.0;
        for (int j = 0; j < NJ; j++) s->acc[j] = 0.0;
    }
    s->sub++;

    b3SharedMemoryStatusHandle st = b3SubmitClientCommandAndWaitStatus(cl, b3RequestActualStateCommandInit(cl, s->arm));
    const double* Q = 0;
    const double* QD = 0;
    if (!st || !b3GetStatusActualState(st, 0, 0, 0, 0, &Q, &QD, 0) || !Q || !QD) {
        s->failed++;
        return 0;
    }
    double q[NJ], v[NJ], t[NJ], k[NJ], tau[NJ];
    for (int j = 0; j < NJ; j++) {
        q[j] = Q[s->qidx[j]];
        v[j] = QD[s->uidx[j]];
    }
    s->sat |= servo_torques(s, q, v, t, s->u, k);
    if (s->implicit && s->sub == 1 && !read_mass(s, cl, q)) {
        s->failed++;
        return 0;
    }
    if (s->implicit)
        implicit_step(s, v, t, k, tau);
    else
        for (int j = 0; j < NJ; j++) tau[j] = t[j];

    // A torque command adds to the multibody's joint torques, and PyBullet's Bullet clears those once per
    // stepSimulation call, after all its sub-steps (BT_USE_VIRTUAL_CLEARFORCES_AND_GRAVITY). So each sub-step adds
    // the change from what the accumulator holds, tracked here as the engine sums it. acc + (tau - acc) can miss
    // tau by an ulp where the subtraction rounds: then a second (rarely a third) command adds what is left, so the
    // engine holds exactly tau, as when each physics step is a stepSimulation call of its own.
    for (int pass = 0; pass < 3; pass++) {
        int need = 0;
        for (int j = 0; j < NJ; j++) need |= (s->acc[j] != tau[j]) << j;
        if (!need) break;
        b3SharedMemoryCommandHandle cmd = b3JointControlCommandInit2(cl, s->arm, s->torque_mode);
        for (int j = 0; j < NJ; j++) {
            if (!(need >> j & 1)) continue;
            const double delta = tau[j] - s->acc[j];
            b3JointControlSetDesiredForceTorque(cmd, s->uidx[j], delta);
            s->acc[j] = s->acc[j] + delta;
        }
        b3SubmitClientCommandAndWaitStatus(cl, cmd);
    }
    for (int j = 0; j < NJ; j++) s->inexact += s->acc[j] != tau[j];
    return 0;
}

// After the tick's last sub-step: the arm's joints and its cup link's frame from one state request (with forward
// kinematics, as getLinkState(computeForwardKinematics=1) asks), then each block's base pose, into `out`.
static int read_after_tick(Slot* s, b3PhysicsClientHandle cl)
{
    b3SharedMemoryCommandHandle cmd = b3RequestActualStateCommandInit(cl, s->arm);
    b3RequestActualStateCommandComputeForwardKinematics(cmd, 1);
    b3SharedMemoryStatusHandle st = b3SubmitClientCommandAndWaitStatus(cl, cmd);
    const double* Q = 0;
    const double* QD = 0;
    struct b3LinkState ls;
    if (!st || !b3GetStatusActualState(st, 0, 0, 0, 0, &Q, &QD, 0) || !Q || !QD) return 0;
    double* o = s->out + NJ + 2;
    for (int j = 0; j < NJ; j++) {
        o[j] = Q[s->qidx[j]];
        o[NJ + j] = QD[s->uidx[j]];
    }
    if (!b3GetLinkState(cl, st, s->cup_link, &ls)) return 0;
    o += 2 * NJ;
    memcpy(o, ls.m_worldLinkFramePosition, 3 * sizeof(double));
    memcpy(o + 3, ls.m_worldLinkFrameOrientation, 4 * sizeof(double));
    for (int b = 0; b < s->nblocks; b++) {
        o += 7;
        st = b3SubmitClientCommandAndWaitStatus(cl, b3RequestActualStateCommandInit(cl, s->blocks[b]));
        if (!st || !b3GetStatusActualState(st, 0, 0, 0, 0, &Q, 0, 0) || !Q) return 0;
        memcpy(o, Q, 7 * sizeof(double));  // the base position and orientation, as getBasePositionAndOrientation
    }
    return 1;
}

__attribute__((visibility("default"))) int postTickPluginCallback_twinServo(struct b3PluginContext* context)
{
    Slot* s = (Slot*)context->m_userPointer;
    if (!s || !s->enabled || s->sub < s->substeps) return 0;
    if (s->sub > s->substeps) {  // PyBullet stepped past the tick's last step: the tick is not the twin's
        s->out[NJ + 1] = -1.0;
        return 0;
    }
    s->read = read_after_tick(s, context->m_physClient);
    for (int j = 0; j < NJ; j++) s->out[j] = s->u[j];
    s->out[NJ] = s->sat;
    if (s->read && !s->failed && !s->gain_failed) s->out[NJ + 1] = s->tick;
    return 0;
}

}  // extern "C"
