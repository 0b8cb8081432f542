# SIS, global feature (paper §III-B, Eq. 4): reconstruction. Widths null = solved for the budget.
_target_: methods.sis.SIS
name: sis
latent: 64
n_freqs: 10
fourier_scale: ${variant_settings.fourier_scale}  # pi (paper Eq. 3) | 2pi (reference code)
depths: null             # per-part hidden layers; null = family layout (methods/budget.py)
widths: null             # per-part widths; null = solved (or from width × width_ratios)
width: null              # width of the largest part; null = solved for the budget
width_ratios: null       # per-part width / width; null = family layout (face eyes 80/256)
activation: gelu
family: ${oc.select:dataset.kind,null}     # face | body: paper budget + default layout
budget: ${oc.select:params.budget,null}     # absolute decoder target; null = paper budget × scale
budget_scale: ${oc.select:params.budget_scale,1.0}
count: ${oc.select:params.count,decoder}    # decoder (paper column) | total
