/* msd_human_delayed.c - msd_human with a human reaction delay on the perceived robot state (the
 * voluntary point in follow mode; the contact is not delayed; see msd_core.h) */
#include "msd_core.h"
