/*
 * daqp_model.h - the model of daqp_model.c (a DAQP workspace over copies of the problem's
 * arrays), shared with qp_kernel.c (the per-solve kernel of the Python library's DAQP path).
 */
#ifndef DAQP_MODEL_H
#define DAQP_MODEL_H

#include "api.h"
#include "utils.h"

#if defined(__GNUC__)
#define DM_API __attribute__((visibility("default")))
#else
#define DM_API
#endif

typedef struct {
    DAQPWorkspace work;
    DAQPProblem qp;
    double *H, *f, *A, *bup, *blo;
    int *sense;
    double *mu_save; /* DAQP's M u buffer while work.Mu is NULL (dm_rowwise_mu) */
} dm_model;

#endif
