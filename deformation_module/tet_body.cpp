// SPDX-License-Identifier: GPL-3.0-or-later
// Placeholder so the tree builds while the body model is written (issue #4).
#include "deformation_module/tet_body.h"
