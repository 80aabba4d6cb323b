# @package env
# the arm's own smooth dynamics in pure JAX (serial hinge chains; armjax/physics/chain.py)
physics: chain
