"""qdgset.report"""
