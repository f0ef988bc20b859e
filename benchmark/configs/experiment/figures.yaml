# The paper's figures built from Table 1's runs and the dataset: confusion matrix, hard samples,
# scene-type distribution of the split, one example scene per type.
name: figures
source: table1
rows:
  - {row: multitask_color, method: Multi-task, input: XYZ+colour}
evaluate:
  key: data.crop_ratio
  values: {smoke: [1.0], quick: [1.0], paper: [1.0]}
