# Root config shared by every entry point (prepare, train, evaluate, report, params).
# Groups mirror the code: dataset/ (data_pipelines), method/ (methods), task/, profile/.
defaults:
  - dataset: synth_face
  - _self_

seed: 2

paths:
  data: data
  prepared: ${paths.data}/prepared/${dataset.name}-${dataset.size}
  sphere: ${paths.data}/sphere/${dataset.name}-${dataset.size}
  hierarchy: ${paths.data}/hierarchy/${dataset.name}-${dataset.size}
