/* config.h - spring_human: value references and model data */
#ifndef CONFIG_H
#define CONFIG_H

#define MODEL_IDENTIFIER "spring_human"
#define MODEL_GUID "{c46ea1ca-adc7-403f-ac94-60a7c36f6545}"

enum { /* Real value references (= index in modelDescription.xml minus 1) */
    VR_POS_X, VR_POS_Y, VR_POS_Z,
    VR_FORCE_X, VR_FORCE_Y, VR_FORCE_Z,
    VR_STIFFNESS,
    VR_PATH, /* 7 path parameters, see wpl_path_at */
    VR_TARGET_X = VR_PATH + 7, VR_TARGET_Y, VR_TARGET_Z,
    N_REAL
};

enum { VR_TARGET_MODE, N_INTEGER }; /* Integer value references */

#define TARGET_SAME_X 0
#define TARGET_NEAREST 1

typedef struct {
    int unused;
} ModelData;

#endif
