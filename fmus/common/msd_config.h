/* msd_config.h - value references and model data shared by msd_human and msd_human_delayed;
 * included by their config.h after MODEL_IDENTIFIER, MODEL_GUID and MSD_DELAYED are defined. */
#ifndef MSD_CONFIG_H
#define MSD_CONFIG_H

enum { /* Real value references (= index in modelDescription.xml minus 1) */
    VR_POS_X, VR_POS_Y, VR_POS_Z,
    VR_VEL_X, VR_VEL_Y, VR_VEL_Z,
    VR_ITERATION, VR_LEARNING,
    VR_FORCE_X, VR_FORCE_Y, VR_FORCE_Z,
    VR_MASS, VR_STIFFNESS, VR_DAMPING, VR_CONTACT_STIFFNESS, VR_CONTACT_DAMPING,
    VR_PERIOD, VR_PERIOD_SPREAD, VR_SUBSTEP,
#if MSD_DELAYED
    VR_REACTION_DELAY,
#endif
    VR_PATH, /* 7 path parameters, see wpl_path_at */
    VR_VOLUNTARY_X = VR_PATH + 7, VR_VOLUNTARY_Y, VR_VOLUNTARY_Z,
    VR_HAND_X, VR_HAND_Y, VR_HAND_Z,
    VR_ITERATION_PERIOD, VR_ITERATION_START,
    N_REAL
};

enum { VR_SEED, VR_PROGRESSION_MODE, N_INTEGER }; /* Integer value references */

enum { PROGRESSION_TIME = 0, PROGRESSION_FOLLOW = 1 }; /* values of progression_mode */

typedef struct {
    double xa[3], va[3];   /* hand position and velocity */
    int gripping;          /* hand on the handle: force = contact force, else 0 */
    int started;           /* the first fmi2DoStep has run */
    int restart_pending;   /* a new iteration was seen: restart the voluntary motion at the next grip */
    long long iteration;   /* iteration k of the running voluntary motion */
    double t_start, period; /* start time and duration T_k of the voluntary motion (T_k: time
                               mode only; 0 in follow mode, where no period is drawn) */
#if MSD_DELAYED
    History history;       /* robot pos (3) and vel (3) at communication points (perceived robot) */
#endif
} ModelData;

#endif
