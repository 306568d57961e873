/* fmu_symbol.h: the external names of a native FMU's own C code, prefixed in a source build.
 *
 * Several source FMUs link into one program (e.g. a HIL target image) when each is compiled
 * with FMI2_FUNCTION_PREFIX defined to its model identifier and an underscore (FMI 2.0,
 * section 2.1.1), e.g. -DFMI2_FUNCTION_PREFIX=BicyclePlantNative_: the standard
 * fmi2Functions.h then names the FMI functions BicyclePlantNative_fmi2Instantiate etc., and
 * FMU_SYMBOL gives every other external name of the FMU (its model, its tables, its helper
 * functions) the same prefix.  Without FMI2_FUNCTION_PREFIX (the shared library of the FMU,
 * the plant's Python accelerator) every name stays as written.
 *
 * Each header renames the external names it declares, as fmi2Functions.h does:
 *     #define plant_step FMU_SYMBOL(plant_step)
 * so the code uses the plain names.  Everything else in the sources is static.
 */
#ifndef BIKEFMU_FMU_SYMBOL_H
#define BIKEFMU_FMU_SYMBOL_H

#ifdef FMI2_FUNCTION_PREFIX
#define FMU_SYMBOL_PASTE(prefix, name) prefix##name
#define FMU_SYMBOL_EXPAND(prefix, name) FMU_SYMBOL_PASTE(prefix, name)
#define FMU_SYMBOL(name) FMU_SYMBOL_EXPAND(FMI2_FUNCTION_PREFIX, name)
#else
#define FMU_SYMBOL(name) name
#endif

#endif
