"""evoplat's Alembic environment and revisions (installed as the package ``evoplat_migrations``).

Run them with ``evoplat db upgrade``; ``evoplat.store`` builds the Alembic configuration in code,
so no alembic.ini is needed.
"""
