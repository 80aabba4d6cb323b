name: different_encoders
options:
  bins: 5
  hidden: [32]
