/* UnfoldingController: sizes and per-instance data (the variables' values live in r/iv). */
#ifndef CONFIG_H
#define CONFIG_H

#define MODEL_IDENTIFIER UnfoldingController
#define NX 4 /* qhat1, qhat2, vhat1, vhat2 */
#define NZ 0 /* no event indicators: u jumps with sigma, the observer's right-hand side does not */

#include "sampled_layout.h" /* generated from billiard_unfolding.sampled: SAMPLED_NX, X_*, P_*, D_* */
#include "variables.h"      /* generated from model.json: NV, NR, NI, VR_<name>, VARS, INSTANTIATION_TOKEN */

typedef struct {
    double r[NR];          /* Real variables by value reference (r[0] unused: time) */
    int32_t iv[NI];        /* Integer variables, value reference NR + index */
    double x[SAMPLED_NX];  /* the controller's state (copy index, last q_inf, observer, ...) */
    double h_last;         /* the last communication step size (outputs between steps) */
    int noise_warned;      /* the warning that the samples disagree with noise_std was given */
} ModelData;

#endif
