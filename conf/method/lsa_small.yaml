# LSA-small baseline (Gao et al. AAAI 2021): LSA-Conv encoder + LSA-small conv decoder.
_target_: methods.lsa_small.LSASmall
name: lsa_small
latent: 64
channels: null           # null = solved (methods/budget.py): face [128, c1, 32, 32, 16, 3], body [128, c1, 64, 32, 16, 3]; c1 alone, else all channels × α (small budgets)
family: ${oc.select:dataset.kind,null}     # face | body: paper budget + default layout
budget: ${oc.select:params.budget,null}     # absolute decoder target; null = paper budget × scale
budget_scale: ${oc.select:params.budget_scale,1.0}
count: ${oc.select:params.count,decoder}    # decoder (paper column) | total
