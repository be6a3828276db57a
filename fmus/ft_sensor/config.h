/* config.h - ft_sensor: value references and model data */
#ifndef CONFIG_H
#define CONFIG_H

#include "wpl_types.h"

#define MODEL_IDENTIFIER "ft_sensor"
#define MODEL_GUID "{4c91ab65-cc51-4ab4-93c9-0fa18fc895eb}"

enum { /* Real value references (= index in modelDescription.xml minus 1) */
    VR_FORCE_X, VR_FORCE_Y, VR_FORCE_Z,
    VR_MEASURED_X, VR_MEASURED_Y, VR_MEASURED_Z,
    VR_SAMPLE_RATE, VR_NOISE_SIGMA, VR_BIAS_X, VR_BIAS_Y, VR_BIAS_Z, VR_DRIFT, VR_QUANTUM,
    VR_SATURATION, VR_DELAY,
    VR_SAMPLE_TIME,
    N_REAL
};

enum { VR_SEED, N_INTEGER }; /* Integer value references */

typedef struct {
    long long k;        /* index of the held sample, taken at t_k = k / sample_rate */
    double held[3];     /* its value */
    History history;    /* true force (3) at communication points */
} ModelData;

#endif
