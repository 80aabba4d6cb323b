name: multi_discrete
options:
  bins: 5
