"""evsafe.envs"""
