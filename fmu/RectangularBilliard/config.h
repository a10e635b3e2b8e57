/* RectangularBilliard: sizes and per-instance data (the variables' values live in r/iv). */
#ifndef CONFIG_H
#define CONFIG_H

#define MODEL_IDENTIFIER RectangularBilliard
#define NX 4 /* q1, q2, dq1, dq2 */
#define NZ 4 /* one per edge: L, R, B, T */

#include "variables.h" /* generated from model.json: NV, NR, NI, VR_<name>, VARS, INSTANTIATION_TOKEN */

typedef struct {
    double r[NR];   /* Real variables by value reference (r[0] unused: time) */
    int32_t iv[NI]; /* Integer variables, value reference NR + index */
} ModelData;

#endif
