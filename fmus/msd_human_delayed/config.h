/* config.h - msd_human_delayed: identity of the FMU (value references and data: common/msd_config.h) */
#ifndef CONFIG_H
#define CONFIG_H

#include "wpl_types.h"

#define MODEL_IDENTIFIER "msd_human_delayed"
#define MODEL_GUID "{aca0defa-ed7d-415f-adad-abce730b088c}"
#define MSD_DELAYED 1

#include "msd_config.h"

#endif
