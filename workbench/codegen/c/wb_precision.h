/* The controller's real type, fixed when the package was generated: ${PRECISION}
 * (workbench codegen --precision ${PRECISION}).
 *
 * Template of the suspension workbench (workbench/codegen/c/wb_precision.h). The type is a
 * typedef, not a macro one could override: a package is of one precision, its generated
 * law is written for it (in float: f-suffixed literals and fmaxf/fminf, nothing in
 * double), and its functions carry the precision in their symbol names
 * (wb_controller_step is wb_controller_step_${SYMBOL}), so that an application compiled
 * against another precision's header does not link with these objects. The tail after
 * the precision is the package's configuration id (WB_CONFIGURATION_ID, a hash of its
 * headers and its wrapper): a header of another package (another controller, plant,
 * delay or precision: another struct layout) does not link with these objects either.
 */
#ifndef WB_PRECISION_H
#define WB_PRECISION_H

#ifdef wb_ctrl_real
#error "this package is ${PRECISION} precision: regenerate it (workbench codegen --precision float|double) instead of defining wb_ctrl_real"
#endif
#if defined(__FAST_MATH__) || (defined(__FINITE_MATH_ONLY__) && __FINITE_MATH_ONLY__)
#error "the controller needs IEEE arithmetic (isfinite checks, compensated sums): no -ffast-math, no -ffinite-math-only"
#endif

typedef ${REAL} wb_ctrl_real;

#define WB_PRECISION "${PRECISION}"
#define WB_PRECISION_BYTES ${REAL_BYTES}
/* The symbols' suffix: the precision (f32: float, f64: double) and the configuration id. */
#define WB_SYMBOL_SUFFIX "${SYMBOL}"
#define WB_CONFIGURATION_ID "${CONFIGURATION_ID}"

#endif /* WB_PRECISION_H */
