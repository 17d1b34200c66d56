//! `#[derive(Options)]`: a configuration section whose every option is declared once, on its
//! field — its doc comment, its default and its allowed range — and from which the section's
//! `Default`, its range checks and its entries of the options reference are generated.
//!
//! ```ignore
//! #[derive(Options, Serialize, Deserialize)]
//! #[options(section = "ppo")]
//! pub struct PpoSettings {
//!     /// Adam's learning rate η̄ for Θ.
//!     #[option(default = 3e-4, range = "(0, 1]")]
//!     pub lr: f64,
//!     /// N̄: rollouts collected per main-phase iteration.
//!     #[option(default = 25, range = "[1, MAX_COUNT]")]
//!     pub rollouts_per_iter: usize,
//! }
//! ```
//!
//! generates `impl Default for PpoSettings`, `PpoSettings::check_ranges(&self) ->
//! Result<(), options::OptionError>` (the error names `ppo.lr`, the value and the range) and
//! `PpoSettings::options() -> Vec<options::OptionInfo>` (key, type, doc, range, in declaration
//! order). A range is `[lo, hi]`, `(lo, hi]`, `[lo, hi)` or `(lo, hi)` with Rust expressions
//! for the ends, checked for `f64` and integer fields (and their `Option`s, when given); a
//! field without `default` takes `Default::default()`, one without `range` is not checked here.

use proc_macro::TokenStream;
use proc_macro2::TokenStream as Tokens;
use quote::quote;
use syn::{parse_macro_input, Data, DeriveInput, Expr, Fields, GenericArgument, LitStr, Type};

/// See the crate's documentation.
#[proc_macro_derive(Options, attributes(options, option))]
pub fn derive_options(input: TokenStream) -> TokenStream {
    let input = parse_macro_input!(input as DeriveInput);
    match expand(&input) {
        Ok(t) => t.into(),
        Err(e) => e.to_compile_error().into(),
    }
}

/// The scalar kinds a range is checked for.
#[derive(Clone, Copy, PartialEq)]
enum Kind {
    Real,
    Int,
}

/// One declared range: its ends and whether each is included.
struct Range {
    lo: Expr,
    lo_in: bool,
    hi: Expr,
    hi_in: bool,
}

/// One field's declaration.
struct Field {
    ident: syn::Ident,
    ty: Type,
    doc: String,
    default: Option<Expr>,
    range: Option<Range>,
    /// `#[option(section)]`: a nested section (itself `Options`), its keys under its own
    /// section name.
    nested: bool,
}

fn expand(input: &DeriveInput) -> syn::Result<Tokens> {
    let name = &input.ident;
    let section = section_of(input)?;
    let Data::Struct(data) = &input.data else {
        return Err(syn::Error::new_spanned(name, "Options: a struct only"));
    };
    let Fields::Named(named) = &data.fields else {
        return Err(syn::Error::new_spanned(name, "Options: named fields only"));
    };
    let fields: Vec<Field> = named
        .named
        .iter()
        .map(field_of)
        .collect::<syn::Result<_>>()?;

    let defaults = fields.iter().map(|f| {
        let id = &f.ident;
        match &f.default {
            Some(e) => quote! { #id: #e },
            None => quote! { #id: ::core::default::Default::default() },
        }
    });
    let mut checks = Vec::new();
    for f in &fields {
        if f.nested {
            let id = &f.ident;
            checks.push(quote! { self.#id.check_ranges()?; });
        } else if let Some(r) = &f.range {
            checks.push(check_of(f, r, &section)?);
        }
    }
    let infos = fields.iter().map(|f| {
        if f.nested {
            let ty = &f.ty;
            quote! { v.extend(<#ty>::options()); }
        } else {
            let i = info_of(f, &section);
            quote! { v.push(#i); }
        }
    });
    let (imp, ty, wh) = input.generics.split_for_impl();
    Ok(quote! {
        impl #imp ::core::default::Default for #name #ty #wh {
            fn default() -> Self {
                Self { #(#defaults,)* }
            }
        }

        impl #imp #name #ty #wh {
            /// Every option of the section with a declared range is within it; the error
            /// names the key, the value and the range.
            pub fn check_ranges(&self) -> ::core::result::Result<(), ::options::OptionError> {
                #(#checks)*
                ::core::result::Result::Ok(())
            }

            /// The section's options in declaration order: key, type, doc and range (the
            /// options reference).
            pub fn options() -> ::std::vec::Vec<::options::OptionInfo> {
                let mut v = ::std::vec::Vec::new();
                #(#infos)*
                v
            }
        }
    })
}

/// `#[options(section = "...")]` on the struct: the prefix of its keys ("" for the top level).
fn section_of(input: &DeriveInput) -> syn::Result<String> {
    let mut section = None;
    for a in &input.attrs {
        if a.path().is_ident("options") {
            a.parse_nested_meta(|m| {
                if m.path.is_ident("section") {
                    section = Some(m.value()?.parse::<LitStr>()?.value());
                    Ok(())
                } else {
                    Err(m.error("Options: expected `section = \"...\"`"))
                }
            })?;
        }
    }
    section.ok_or_else(|| {
        syn::Error::new_spanned(
            &input.ident,
            "Options: #[options(section = \"...\")] missing",
        )
    })
}

fn field_of(f: &syn::Field) -> syn::Result<Field> {
    let ident = f.ident.clone().expect("named field");
    let mut doc = Vec::new();
    let (mut default, mut range, mut nested) = (None, None, false);
    for a in &f.attrs {
        if a.path().is_ident("doc") {
            if let syn::Meta::NameValue(nv) = &a.meta {
                if let Expr::Lit(syn::ExprLit {
                    lit: syn::Lit::Str(s),
                    ..
                }) = &nv.value
                {
                    doc.push(s.value().trim().to_string());
                }
            }
        } else if a.path().is_ident("option") {
            a.parse_nested_meta(|m| {
                if m.path.is_ident("default") {
                    default = Some(m.value()?.parse::<Expr>()?);
                    Ok(())
                } else if m.path.is_ident("section") {
                    nested = true;
                    Ok(())
                } else if m.path.is_ident("range") {
                    let s = m.value()?.parse::<LitStr>()?;
                    range = Some(parse_range(&s)?);
                    Ok(())
                } else {
                    Err(m
                        .error("Options: expected `default = ...`, `range = \"...\"` or `section`"))
                }
            })?;
        }
    }
    let doc = doc
        .into_iter()
        .filter(|l| !l.is_empty())
        .collect::<Vec<_>>()
        .join(" ");
    Ok(Field {
        ident,
        ty: f.ty.clone(),
        doc,
        default,
        range,
        nested,
    })
}

/// `"[lo, hi]"` and its half-open and open forms; the ends are Rust expressions.
fn parse_range(s: &LitStr) -> syn::Result<Range> {
    let text = s.value();
    let t = text.trim();
    let bad = || {
        syn::Error::new_spanned(
            s,
            "Options: a range is \"[lo, hi]\", \"(lo, hi]\", \"[lo, hi)\" or \"(lo, hi)\"",
        )
    };
    let (first, last) = (
        t.chars().next().ok_or_else(bad)?,
        t.chars().last().ok_or_else(bad)?,
    );
    let lo_in = match first {
        '[' => true,
        '(' => false,
        _ => return Err(bad()),
    };
    let hi_in = match last {
        ']' => true,
        ')' => false,
        _ => return Err(bad()),
    };
    let inner = &t[1..t.len() - 1];
    // The comma between the ends, outside any parentheses of the expressions.
    let mut depth = 0i32;
    let mut at = None;
    for (i, c) in inner.char_indices() {
        match c {
            '(' | '[' => depth += 1,
            ')' | ']' => depth -= 1,
            ',' if depth == 0 => {
                if at.is_some() {
                    return Err(bad());
                }
                at = Some(i);
            }
            _ => {}
        }
    }
    let at = at.ok_or_else(bad)?;
    let parse = |e: &str| {
        syn::parse_str::<Expr>(e.trim())
            .map_err(|err| syn::Error::new_spanned(s, format!("Options: range end {e:?}: {err}")))
    };
    Ok(Range {
        lo: parse(&inner[..at])?,
        lo_in,
        hi: parse(&inner[at + 1..])?,
        hi_in,
    })
}

/// The scalar kind of `ty` (`f64`, an integer) and whether it is wrapped in `Option`.
fn kind_of(ty: &Type) -> Option<(Kind, bool)> {
    let Type::Path(p) = ty else { return None };
    let seg = p.path.segments.last()?;
    let name = seg.ident.to_string();
    match name.as_str() {
        "f64" => Some((Kind::Real, false)),
        "usize" | "u64" | "u32" => Some((Kind::Int, false)),
        "Option" => {
            let syn::PathArguments::AngleBracketed(a) = &seg.arguments else {
                return None;
            };
            let Some(GenericArgument::Type(inner)) = a.args.first() else {
                return None;
            };
            match kind_of(inner)? {
                (k, false) => Some((k, true)),
                _ => None,
            }
        }
        _ => None,
    }
}

fn key_of(f: &Field, section: &str) -> String {
    if section.is_empty() {
        f.ident.to_string()
    } else {
        format!("{section}.{}", f.ident)
    }
}

fn check_of(f: &Field, r: &Range, section: &str) -> syn::Result<Tokens> {
    let Some((kind, optional)) = kind_of(&f.ty) else {
        return Err(syn::Error::new_spanned(
            &f.ty,
            "Options: a range needs an f64 or integer field (or an Option of one)",
        ));
    };
    let key = key_of(f, section);
    let id = &f.ident;
    let (lo, hi, lo_in, hi_in) = (&r.lo, &r.hi, r.lo_in, r.hi_in);
    let check = match kind {
        Kind::Real => quote! {
            ::options::check_real(#key, v, ::options::Range { lo: #lo, lo_in: #lo_in, hi: #hi, hi_in: #hi_in, integer: false })?;
        },
        Kind::Int => {
            // Integers: the open ends as the nearest included ones.
            let lo = if lo_in {
                quote! { #lo }
            } else {
                quote! { (#lo) + 1 }
            };
            let hi = if hi_in {
                quote! { #hi }
            } else {
                quote! { (#hi) - 1 }
            };
            quote! { ::options::check_int(#key, v as u64, (#lo) as u64, (#hi) as u64)?; }
        }
    };
    Ok(if optional {
        quote! { if let ::core::option::Option::Some(v) = self.#id { #check } }
    } else {
        quote! { { let v = self.#id; #check } }
    })
}

fn info_of(f: &Field, section: &str) -> Tokens {
    let key = key_of(f, section);
    let ty = &f.ty;
    let ty_s = quote!(#ty).to_string().replace(' ', "");
    let doc = &f.doc;
    let range = match (&f.range, kind_of(&f.ty)) {
        (Some(r), Some((kind, _))) => {
            let (lo, hi, lo_in, hi_in) = (&r.lo, &r.hi, r.lo_in, r.hi_in);
            let int = kind == Kind::Int;
            quote! {
                ::core::option::Option::Some(::options::Range {
                    lo: (#lo) as f64, lo_in: #lo_in, hi: (#hi) as f64, hi_in: #hi_in, integer: #int,
                })
            }
        }
        _ => quote! { ::core::option::Option::None },
    };
    quote! {
        ::options::OptionInfo { key: #key, ty: #ty_s, doc: #doc, range: #range }
    }
}
