"""qdgset.sim"""
