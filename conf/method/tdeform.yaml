# TDeform baseline (3D-CODED-style template deformation): LSA-Conv encoder + point MLP.
_target_: methods.tdeform.TDeform
name: tdeform
latent: 64
base: template           # template (paper: template + offset) | mean_direct (reference code)
input_scale: unit        # unit (centred, unit RMS radius) | metres (reference code)
depth: null              # null = family default (face 6, body 8)
width: null              # null = solved for the budget
activation: gelu
family: ${oc.select:dataset.kind,null}     # face | body: paper budget + default layout
budget: ${oc.select:params.budget,null}     # absolute decoder target; null = paper budget × scale
budget_scale: ${oc.select:params.budget_scale,1.0}
count: ${oc.select:params.count,decoder}    # decoder (paper column) | total
