# BCI baseline: barycentric interpolation of the sampled input points (no parameters).
_target_: methods.bci.BCI
name: bci
space: metric            # metric (interpolate metres) | input (interpolate model-space inputs)
family: ${oc.select:dataset.kind,null}
