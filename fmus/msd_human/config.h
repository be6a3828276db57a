/* config.h - msd_human: identity of the FMU (value references and data: common/msd_config.h) */
#ifndef CONFIG_H
#define CONFIG_H

#include "wpl_types.h"

#define MODEL_IDENTIFIER "msd_human"
#define MODEL_GUID "{c62a0f96-f2a4-4a2a-8b56-b9c0e2da6dcf}"
#define MSD_DELAYED 0

#include "msd_config.h"

#endif
