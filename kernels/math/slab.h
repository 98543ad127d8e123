// The slab test's distances for every lane type the traversals use (math/slab_lanes.h).
// OpenCL C only: the CPU references test no boxes.
#ifndef CLBVH_MATH_SLAB_H
#define CLBVH_MATH_SLAB_H

#include "shared.h"

#define CLBVH_SL_T float3
#define CLBVH_SL_M int3
#define CLBVH_SL_NAME(n) n##3
#define CLBVH_SL_AS_INT(x) as_int3(x)
#include "slab_lanes.h"

#define CLBVH_SL_T float4
#define CLBVH_SL_M int4
#define CLBVH_SL_NAME(n) n##4
#define CLBVH_SL_AS_INT(x) as_int4(x)
#include "slab_lanes.h"

#define CLBVH_SL_T float8
#define CLBVH_SL_M int8
#define CLBVH_SL_NAME(n) n##8
#define CLBVH_SL_AS_INT(x) as_int8(x)
#include "slab_lanes.h"

#endif  // CLBVH_MATH_SLAB_H
