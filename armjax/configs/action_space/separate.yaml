name: separate
options:
  bins: 5
  hidden: [32]
