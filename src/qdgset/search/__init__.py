"""qdgset.search"""
