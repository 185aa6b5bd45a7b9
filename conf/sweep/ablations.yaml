# @package _global_
# The paper's three-stage ablation (table 2) as one multirun with Hydra's basic sweeper:
#   python run.py -m +sweep=ablations   then   python -m tea.report.tables results/sweeps/ablations --paper
sweep_name: ablations

hydra:
  sweeper:
    params:
      experiment: tea_agrivln,tea_no_seg,tea_no_cls,agrivln
