"""evsafe.algos"""
