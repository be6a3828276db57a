/* wpl_types.h - plain data types used in the models' ModelData (config.h) */
#ifndef WPL_TYPES_H
#define WPL_TYPES_H

#include <stddef.h>

/* desired path y_d(s) = offset + amplitude * sin(omega * s + phase), s in [x_start, x_end], z = plane_z */
typedef struct {
    double amplitude, omega, phase, offset, x_start, x_end, plane_z;
} WplPath;

/* time-stamped input vectors at communication points (wpl_util.h: history_*) */
typedef struct {
    int dim;
    size_t start, count, capacity; /* live entries are [start, start + count) */
    double *t;
    double *v;
} History;

#endif
