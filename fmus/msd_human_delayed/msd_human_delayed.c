/* msd_human_delayed.c - msd_human with a reaction delay on the robot inputs (see msd_core.h) */
#include "msd_core.h"
