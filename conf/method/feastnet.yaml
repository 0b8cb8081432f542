# FeaStNet baseline (Verma et al. CVPR 2018): LSA-Conv encoder + torch_geometric FeaStConv decoder.
_target_: methods.feastnet.FeaStNet
name: feastnet
latent: 64
heads: 9
channels: null           # null = solved (methods/budget.py): [128, c1, 64, 48, 32, 3]; c1 alone, else all channels × α (small budgets)
family: ${oc.select:dataset.kind,null}     # face | body: paper budget + default layout
budget: ${oc.select:params.budget,null}     # absolute decoder target; null = paper budget × scale
budget_scale: ${oc.select:params.budget_scale,1.0}
count: ${oc.select:params.count,decoder}    # decoder (paper column) | total
