# Field-name suffixes are SI unit symbols in lower case (rosidl allows no capitals), see README.md.
# Statistics of one electromagnetic evaluation (all pads of one tick).
uint32 iterations                 # [1] nonlinear iterations (0 for closed-form models)
float64 residual                  # [1] final relative residual of the nonlinear solve (0 if closed form, NaN if unknown)
bool converged                    # true when the solver met its tolerance
float64 compute_time_s            # [s] wall-clock time the evaluation took
string[] keys                     # names of further model-specific statistics ...
float64[] values                  # ... and their values (same length as keys)
