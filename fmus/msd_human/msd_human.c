/* msd_human.c - mass-spring-damper human arm with voluntary motion (see msd_core.h) */
#include "msd_core.h"
