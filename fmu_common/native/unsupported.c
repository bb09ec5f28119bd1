/*
 * unsupported.c -- the FMI 2.0 functions this binary refuses: one logged
 * line naming the modelDescription's capability flag, fmi2Error.
 */
#include "fmi2_python.h"

fmi2Status fmi2CancelStep(fmi2Component c) {
    CHECK_INSTANCE(c, "fmi2CancelStep")
    log_text(in, fmi2Error, "logStatusError",
             "fmi2CancelStep: not supported (doStep is synchronous: canRunAsynchronuously=false)");
    return fmi2Error;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    CHECK_INSTANCE(c, "fmi2GetIntegerStatus")
    (void)s;
    (void)value;
    log_text(in, fmi2Error, "logStatusError", "fmi2GetIntegerStatus: FMI 2.0 defines no Integer status");
    return fmi2Error;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    CHECK_INSTANCE(c, "fmi2GetStringStatus")
    (void)value;
    (void)s;
    log_text(in, fmi2Error, "logStatusError",
             "fmi2GetStringStatus: fmi2PendingStatus is not available (doStep is synchronous)");
    return fmi2Error;
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    CHECK_INSTANCE(c, "fmi2SetRealInputDerivatives")
    (void)vr; (void)nvr; (void)order; (void)value;
    log_text(in, fmi2Error, "logStatusError",
             "fmi2SetRealInputDerivatives: not supported (canInterpolateInputs=false)");
    return fmi2Error;
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    CHECK_INSTANCE(c, "fmi2GetRealOutputDerivatives")
    (void)vr; (void)nvr; (void)order; (void)value;
    log_text(in, fmi2Error, "logStatusError",
             "fmi2GetRealOutputDerivatives: not supported (maxOutputDerivativeOrder=0)");
    return fmi2Error;
}
