/* Internal serialisation of region models, shared with files that embed one (e.g. style models). */
#ifndef CGP_REGION_MODEL_INTERNAL_H
#define CGP_REGION_MODEL_INTERNAL_H

#include "serial.h"

/* File kind of a stand-alone region model file, and the tag/version of the section holding a model. */
#define CGP_REGION_MODEL_KIND CGP_FOURCC('R', 'E', 'G', 'M')
#define CGP_REGION_MODEL_TAG CGP_FOURCC('R', 'M', 'O', 'D')
#define CGP_REGION_MODEL_VERSION 1u

/* Appends the model's section payload to w (check cgp_writer_status afterwards). */
void cgp_region_model_write(const cgp_region_model *model, cgp_writer *w);
/* Reads a section payload written by cgp_region_model_write with the given section version into a new
 * model; CGP_ERR_UNSUPPORTED_VERSION for a newer version, CGP_ERR_BAD_FORMAT for damaged content. */
cgp_status cgp_region_model_read(cgp_reader *r, uint32_t version, const cgp_allocator *allocator,
                                 cgp_region_model **out, cgp_error *err);

#endif
