# Task 1: auto-encode the whole mesh (paper §III-B).
name: reconstruction
normalize: true   # train on per-vertex standardised coordinates
