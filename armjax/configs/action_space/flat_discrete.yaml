name: flat_discrete
options:
  bins: 3
