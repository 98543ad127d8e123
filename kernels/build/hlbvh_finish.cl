// The last step of HLBVH: the top-level nodes' boxes, SAH costs and figures, bottom-up from
// the clusters' (or units') records through the links that build/hlbvh_top.cl wrote, with the
// handshake of Apetrei 2014 (build/handshake.h), and the build's BuildInfo.

#include "handshake.h"
#include "hlbvh.h"
#include "shared.h"

// hlbvh_finish
// Index space: C work-items (any local size), one per cluster; C >= 2.
// The top tree's boxes and figures, bottom-up from the clusters as in apetrei_build: at each
// top node the first arriving work-item stores its child slot and stops, the second merges
// both children (topology from hlbvh_split, boxes and figures from below) and goes on. The top
// levels are not collapsed into leaves: a leaf is a range of sorted positions, and the
// clusters below a top node are not adjacent in that order in general.
// In:  [0] C, [1] first, [2] clusters, [3] cluster_link, [4] top_link, [9] bounds
// In/out: [6] flags (CLBVH_INVALID at the top-level slots on entry and again on exit),
//      [10] status: [0] is copied into info, [1] set to the top tree's depth.
// In/out: [7] aux: the mailboxes (build/handshake.h, mail_put), empty on entry and again on exit.
// Out: [5] nodes (the top-level slots), [8] info (root, depth, counts, root box, SAH cost, status).
__kernel void hlbvh_finish(uint count, __global const uint* first,
                           __global const HlbvhCluster* clusters,
                           __global const uint2* cluster_link, __global const uint2* top_link,
                           __global BvhNode* nodes, __global uint* flags, __global uint* aux,
                           __global BuildInfo* info, __global const SceneBounds* bounds,
                           __global uint* status) {
  const uint j = get_global_id(0);
  if (j >= count) return;
  const float area_unit = area_scale(bounds);
  __global const HlbvhCluster* c = &clusters[j];
  float3 lo = vload3(0, c->lo);
  float3 hi = vload3(0, c->hi);
  uint ref = c->ref;
  uint child_count = c->count;
  TopAux mine = {c->cost, c->height, c->inner, c->leaves};
  uint top_height = 0;  // top-level nodes on the way down from here (a cluster: 0)
  uint2 link = cluster_link[j];
  while (true) {
    const uint s = link.x;
    const uint side = link.y;
    const uint slot = first[s + 1] - 1;
    __global BvhChild* mine_slot = &nodes[slot].child[side];
    vstore3(lo, 0, mine_slot->lo);
    vstore3(hi, 0, mine_slot->hi);
    mine_slot->ref = ref;
    mine_slot->count = child_count;
    // The mailbox protocol of apetrei_build (build/handshake.h, mail_put): the words first, then
    // the exchange; the first arrival stops.
    __global uint* box = aux + (2 * slot + side) * CLBVH_MAIL_WORDS;
    mail_put(box, 0, as_uint(lo.x));
    mail_put(box, 1, as_uint(lo.y));
    mail_put(box, 2, as_uint(lo.z));
    mail_put(box, 3, as_uint(hi.x));
    mail_put(box, 4, as_uint(hi.y));
    mail_put(box, 5, as_uint(hi.z));
    mail_put(box, 6, as_uint(mine.cost));
    mail_put(box, 7, mine.height);
    mail_put(box, 8, mine.inner);
    mail_put(box, 9, mine.leaves);
    mail_put(box, 10, top_height);
    mail_publish();
    if (atomic_xchg(&flags[slot], 0u) == CLBVH_INVALID) return;
    flag_reset(&flags[slot]);  // ready for the next build; nobody reads it again now
    mail_acquire();
    mail_clear(box, TOP_MAIL_WORDS);

    __global uint* sib = aux + (2 * slot + 1 - side) * CLBVH_MAIL_WORDS;
    const float3 sib_lo = (float3)(as_float(mail_take(sib, 0)), as_float(mail_take(sib, 1)),
                                   as_float(mail_take(sib, 2)));
    const float3 sib_hi = (float3)(as_float(mail_take(sib, 3)), as_float(mail_take(sib, 4)),
                                   as_float(mail_take(sib, 5)));
    TopAux sa;
    sa.cost = as_float(mail_take(sib, 6));
    sa.height = mail_take(sib, 7);
    sa.inner = mail_take(sib, 8);
    sa.leaves = mail_take(sib, 9);
    top_height = 1 + max(top_height, mail_take(sib, 10));
    lo = fmin(lo, sib_lo);
    hi = fmax(hi, sib_hi);
    // Left before right whatever the arrival order, so the figures are deterministic.
    const TopAux left = side == 0 ? mine : sa;
    const TopAux right = side == 0 ? sa : mine;
    mine.cost = box_area(lo, hi, area_unit) + (left.cost + right.cost);
    mine.height = 1 + max(left.height, right.height);
    mine.inner = 1 + left.inner + right.inner;
    mine.leaves = left.leaves + right.leaves;
    ref = slot;
    child_count = 0;
    link = top_link[s];
    if (link.x == CLBVH_INVALID) break;
  }

  // Only the work-item that completed the top tree's root gets here.
  info->root = ref;
  info->root_count = 0;
  info->depth = mine.height;
  info->inner_nodes = mine.inner;
  info->leaves = mine.leaves;
  vstore3(lo, 0, info->root_lo);
  vstore3(hi, 0, info->root_hi);
  const float root_area = box_area(lo, hi, area_unit);
  info->sah_cost = root_area > 0.0f ? clbvh_div(mine.cost, root_area) : (float)mine.leaves;
  info->status = status[0];
  status[1] = top_height;
}
